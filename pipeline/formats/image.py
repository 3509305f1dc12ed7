"""Windowed reading of an OHRC image file (the raw array a PDS4 label describes).

The file holds ``lines`` x ``samples`` pixels in row-major order (PDS4 "Last Index Fastest",
axis 1 Line, axis 2 Sample) starting ``offset_bytes`` into the file. Windows are given in
full-image pixel indices: ``x`` counts samples (columns), ``y`` counts lines (rows), both from
0 at the first pixel. The file is memory-mapped, so a read costs memory in proportion to the
window, never to the image.
"""

from __future__ import annotations

import hashlib
import mmap
import operator
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

import numpy as np

from pipeline.errors import ImageError
from pipeline.formats.label import ProductLabel

DTYPES: dict[str, str] = {
    "UnsignedByte": "u1",
    "SignedByte": "i1",
    "UnsignedMSB2": ">u2",
    "UnsignedLSB2": "<u2",
    "SignedMSB2": ">i2",
    "SignedLSB2": "<i2",
    "IEEE754MSBSingle": ">f4",
    "IEEE754LSBSingle": "<f4",
}
"""numpy dtype of each supported PDS4 element data type (OHRC products are UnsignedByte)."""


class OhrcImage:
    """An open OHRC image: ``read_window`` returns pixels; use as a context manager or close().

    Build it with ``OhrcImage.open(label)``, which checks the file against the label first.
    """

    def __init__(
        self, label: ProductLabel, path: Path, dtype: np.dtype, stream: BinaryIO, mapping: mmap.mmap
    ) -> None:
        self.label = label
        self.path = path
        self.dtype = dtype
        self._stream = stream
        self._mapping: mmap.mmap | None = mapping
        self._pixels: np.ndarray | None = np.ndarray(
            (label.lines, label.samples), dtype=dtype, buffer=mapping, offset=label.offset_bytes
        )

    @classmethod
    def open(cls, label: ProductLabel, verify_md5: bool = False) -> OhrcImage:
        """Open the image file next to the label, checking it exists and is large enough.

        The file must hold ``offset_bytes + lines * samples * itemsize`` bytes and, when the
        label states ``file_size``, exactly that many. With ``verify_md5`` the file's MD5 is
        computed (streamed) and compared with the label's. Raises ImageError otherwise.
        """
        path = label.image_path
        if path is None:
            raise ImageError(
                f"{label.label_path}: the label names no image file ({label.label_format} label)"
            )
        dtype = _dtype(label)
        if not path.is_file():
            raise ImageError(f"image missing: {path}")
        _check_size(label, path, path.stat().st_size, dtype.itemsize)
        if verify_md5:
            _check_md5(label, path)
        stream = path.open("rb")
        try:
            mapping = mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ)
        except (OSError, ValueError) as error:
            stream.close()
            raise ImageError(f"{path}: cannot map the image file: {error}") from error
        return cls(label, path, dtype, stream, mapping)

    @property
    def shape(self) -> tuple[int, int]:
        """(lines, samples) of the full image."""
        return self.label.lines, self.label.samples

    def read_window(self, x: int, y: int, width: int, height: int) -> np.ndarray:
        """Pixels of the window at sample ``x``, line ``y`` (full-image indices, from 0).

        Returns a new native-byte-order array of shape (height, width) in the image's data
        type (uint8 for OHRC). Raises ImageError when the window is empty or leaves the image.
        """
        if self._pixels is None:
            raise ValueError(f"{self.path}: read from a closed image")
        x, y, width, height = (operator.index(v) for v in (x, y, width, height))
        lines, samples = self.shape
        if width < 1 or height < 1 or x < 0 or y < 0 or x + width > samples or y + height > lines:
            raise ImageError(
                f"{self.path}: window x={x} y={y} width={width} height={height} "
                f"is empty or outside the image of {samples} samples x {lines} lines"
            )
        window = self._pixels[y : y + height, x : x + width]
        return np.array(window, dtype=self.dtype.newbyteorder("="), copy=True)

    def close(self) -> None:
        """Release the memory map and the file; reading afterwards raises ValueError."""
        self._pixels = None
        if self._mapping is not None:
            self._mapping.close()
            self._mapping = None
        self._stream.close()

    def __enter__(self) -> OhrcImage:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.close()


def _dtype(label: ProductLabel) -> np.dtype:
    """The numpy dtype of the label's data type."""
    if label.data_type not in DTYPES:
        raise ImageError(
            f"{label.label_path}: data type {label.data_type!r} is not supported "
            f"(supported: {', '.join(DTYPES)})"
        )
    return np.dtype(DTYPES[label.data_type])


def _check_size(label: ProductLabel, path: Path, actual: int, itemsize: int) -> None:
    """The file must hold the whole array and agree with the label's file_size (bytes)."""
    needed = label.offset_bytes + label.lines * label.samples * itemsize
    if actual < needed:
        raise ImageError(
            f"{path}: truncated: the label needs {needed} bytes (offset "
            f"{label.offset_bytes} + {label.lines} lines x {label.samples} samples "
            f"x {itemsize} bytes), the file has {actual}"
        )
    if label.file_size is not None and actual != label.file_size:
        raise ImageError(
            f"{path}: the file has {actual} bytes but the label's file_size is {label.file_size}"
        )


def _check_md5(label: ProductLabel, path: Path) -> None:
    """Compare the file's MD5 (computed in chunks) with the label's checksum."""
    if label.md5 is None:
        raise ImageError(f"{label.label_path}: cannot verify {path}: the label has no md5")
    with path.open("rb") as stream:
        digest = hashlib.file_digest(stream, "md5").hexdigest()
    if digest != label.md5.lower():
        raise ImageError(
            f"{path}: MD5 {digest} differs from the label's {label.md5}: the file "
            f"is damaged or is not the one the label describes"
        )
