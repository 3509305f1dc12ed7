"""Atomic file writing: a file appears under its name only once it is complete."""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Literal

import numpy as np

from pipeline.errors import OhrcError


@contextmanager
def atomic_output(path: Path) -> Iterator[IO[bytes]]:
    """A binary stream that becomes ``path`` only when the block ends without error.

    Data go to a hidden temporary file in the same folder, flushed to disk, then renamed
    over ``path``; on error the temporary file is removed and ``path`` is left untouched.
    """
    handle = tempfile.NamedTemporaryFile(
        dir=path.parent, prefix=f".{path.name}.", suffix=".tmp", delete=False
    )
    temporary = Path(handle.name)
    try:
        with handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` for writers that need a file name (GDAL); it is
    renamed to ``path`` when the block ends without error, removed otherwise."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield temporary
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def write_json(data: object, path: Path) -> None:
    """Write JSON (indented, UTF-8) atomically."""
    with atomic_output(Path(path)) as stream:
        stream.write(json.dumps(data, indent=2).encode("utf-8"))


def save_arrays(path: Path, **arrays: np.ndarray) -> None:
    """Write arrays atomically: one array as ``.npy`` (pass it as ``array``), several as
    an uncompressed ``.npz`` under their names."""
    with atomic_output(Path(path)) as stream:
        if Path(path).suffix == ".npy":
            np.save(stream, arrays["array"])
        else:
            write_npz: Callable[..., None] = np.savez  # its stubs take no **dict
            write_npz(stream, **arrays)


def mapped_array(path: Path, name: str) -> np.ndarray:
    """The array ``name`` of an ``.npz`` written by ``save_arrays``, memory-mapped (read
    only): a strided sample of it reads only the pages it touches. An array stored
    compressed (not by ``save_arrays``), or empty, is read whole."""
    with open(path, "rb") as raw, zipfile.ZipFile(raw) as archive:
        member = archive.getinfo(f"{name}.npy")
        with archive.open(member) as stream:
            version = np.lib.format.read_magic(stream)
            read_header = _NPY_HEADERS.get(version)
            if member.compress_type != zipfile.ZIP_STORED or read_header is None:
                with np.load(path) as data:
                    return np.asarray(data[name])
            shape, fortran, dtype = read_header(stream)
            header = stream.tell()
        if 0 in shape:  # nothing to map
            return np.empty(shape, dtype)
        raw.seek(member.header_offset)
        local = raw.read(30)  # the local file header: its name and extra field follow
    start = member.header_offset + 30 + int.from_bytes(local[26:28], "little")
    start += int.from_bytes(local[28:30], "little") + header
    order: Literal["C", "F"] = "F" if fortran else "C"
    return np.memmap(path, dtype=dtype, mode="r", offset=start, shape=shape, order=order)


_NPY_HEADERS = {
    (1, 0): np.lib.format.read_array_header_1_0,
    (2, 0): np.lib.format.read_array_header_2_0,
}
"""The ``.npy`` header readers by format version (numpy writes 1.0, or 2.0 for a very
long header)."""


def existing_file(path: str | Path, field: str) -> str:
    """The absolute path of an existing file named by a job spec's ``field``; OhrcError
    naming the field otherwise."""
    if not isinstance(path, (str, Path)):
        raise OhrcError(f"{field} must name a file, got {path!r}")
    resolved = Path(path).expanduser().resolve()
    if not resolved.is_file():
        raise OhrcError(f"{field}: no file at {resolved}")
    return str(resolved)
