"""Windowed reads of OHRC image files written next to edited copies of a real label."""

from __future__ import annotations

import hashlib
import resource
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import ImageError
from pipeline.formats.image import OhrcImage
from pipeline.formats.label import ProductLabel
from pipeline.formats.pds4 import read_label

PRODUCT = "ch2_ohr_ncp_20240316T2008014680_d_img_d18"
FILE = "pds:File_Area_Observational/pds:File/pds:"
ARRAY = "pds:File_Area_Observational/pds:Array_2D_Image/pds:"
LINES, SAMPLES = 37, 53
MB = 1024 * 1024


def write_product(
    tmp_path: Path,
    fixtures_dir: Path,
    edit_label,
    lines: int,
    samples: int,
    data_type: str = "UnsignedByte",
    offset: int = 0,
    image: bytes | None = None,
    **file_edits: str | None,
) -> ProductLabel:
    """A copy of a real label describing a lines x samples image, with that image written
    (``image`` bytes after ``offset`` zero bytes; None: no image file). ``file_edits`` override
    File elements (file_size, md5_checksum); by default they describe the written file."""
    blob = bytes(offset) + image if image is not None else None
    edits = {
        ARRAY + "Axis_Array[1]/pds:elements": str(lines),
        ARRAY + "Axis_Array[2]/pds:elements": str(samples),
        ARRAY + "offset": str(offset),
        ARRAY + "Element_Array/pds:data_type": data_type,
        FILE + "file_name": f"{PRODUCT}.img",
        FILE + "file_size": str(len(blob)) if blob is not None else "1",
        FILE + "md5_checksum": hashlib.md5(blob or b"").hexdigest(),
    }
    edits.update({FILE + name: value for name, value in file_edits.items()})
    label_path = edit_label(fixtures_dir / f"{PRODUCT}.xml", tmp_path / f"{PRODUCT}.xml", edits)
    if blob is not None:
        (tmp_path / f"{PRODUCT}.img").write_bytes(blob)
    return read_label(label_path)


def ramp(lines: int = LINES, samples: int = SAMPLES, dtype: str = "u1") -> np.ndarray:
    """A test image whose every pixel differs from its neighbours."""
    values = np.arange(lines * samples).reshape(lines, samples) * 7
    return (values % 251).astype(dtype) if dtype == "u1" else (values * 13).astype(dtype)


@pytest.fixture
def small(tmp_path: Path, fixtures_dir: Path, edit_label) -> tuple[ProductLabel, np.ndarray]:
    """A 37 x 53 UnsignedByte product 100 bytes into its file, and its pixels."""
    pixels = ramp()
    label = write_product(
        tmp_path, fixtures_dir, edit_label, LINES, SAMPLES, offset=100, image=pixels.tobytes()
    )
    return label, pixels


@pytest.mark.parametrize(
    ("x", "y", "width", "height"),
    [
        (0, 0, SAMPLES, LINES),
        (5, 7, 10, 4),
        (0, 0, 1, 1),
        (SAMPLES - 1, LINES - 1, 1, 1),
        (SAMPLES - 3, 0, 3, LINES),
        (0, 20, SAMPLES, 2),
    ],
)
def test_read_window_returns_exact_pixels(small, x: int, y: int, width: int, height: int) -> None:
    label, pixels = small
    with OhrcImage.open(label) as image:
        assert image.shape == (LINES, SAMPLES)
        window = image.read_window(x, y, width, height)
    assert window.dtype == np.uint8
    assert window.shape == (height, width)
    np.testing.assert_array_equal(window, pixels[y : y + height, x : x + width])


def test_window_is_an_independent_copy(small) -> None:
    label, pixels = small
    image = OhrcImage.open(label)
    window = image.read_window(0, 0, SAMPLES, 2)
    image.close()
    window[:] = 0  # writable, and still valid after close
    with pytest.raises(ValueError, match="closed"):
        image.read_window(0, 0, 1, 1)


@pytest.mark.parametrize(
    ("data_type", "dtype"),
    [
        ("UnsignedMSB2", ">u2"),
        ("UnsignedLSB2", "<u2"),
        ("IEEE754LSBSingle", "<f4"),
    ],
)
def test_other_data_types(
    tmp_path: Path, fixtures_dir: Path, edit_label, data_type: str, dtype: str
) -> None:
    pixels = ramp(dtype=dtype)
    label = write_product(
        tmp_path,
        fixtures_dir,
        edit_label,
        LINES,
        SAMPLES,
        data_type,
        offset=3,
        image=pixels.tobytes(),
    )
    with OhrcImage.open(label) as image:
        window = image.read_window(4, 9, 20, 6)
    assert window.dtype == np.dtype(dtype).newbyteorder("=")
    np.testing.assert_array_equal(window, pixels[9:15, 4:24])


@pytest.mark.parametrize(
    ("x", "y", "width", "height"),
    [
        (-1, 0, 1, 1),
        (0, -1, 1, 1),
        (SAMPLES - 3, 0, 4, 1),
        (0, LINES - 2, 1, 3),
        (0, 0, 0, 1),
        (0, 0, 1, 0),
        (SAMPLES, 0, 1, 1),
    ],
)
def test_window_outside_the_image(small, x: int, y: int, width: int, height: int) -> None:
    with OhrcImage.open(small[0]) as image:
        with pytest.raises(
            ImageError,
            match=rf"window x={x} y={y} width={width} "
            rf"height={height} is empty or outside the image "
            rf"of {SAMPLES} samples x {LINES} lines",
        ):
            image.read_window(x, y, width, height)


def test_truncated_image(tmp_path: Path, fixtures_dir: Path, edit_label) -> None:
    data = ramp().tobytes()[:-10]
    label = write_product(
        tmp_path, fixtures_dir, edit_label, LINES, SAMPLES, offset=100, image=data
    )
    needed = 100 + LINES * SAMPLES
    with pytest.raises(
        ImageError,
        match=rf"truncated: the label needs {needed} bytes .* the "
        rf"file has {needed - 10}",
    ):
        OhrcImage.open(label)


def test_size_disagreeing_with_label_file_size(
    tmp_path: Path, fixtures_dir: Path, edit_label
) -> None:
    size = LINES * SAMPLES
    label = write_product(
        tmp_path,
        fixtures_dir,
        edit_label,
        LINES,
        SAMPLES,
        image=ramp().tobytes(),
        file_size=str(size + 1),
    )
    with pytest.raises(
        ImageError,
        match=rf"the file has {size} bytes but the label's "
        rf"file_size is {size + 1}",
    ):
        OhrcImage.open(label)


def test_missing_image(tmp_path: Path, fixtures_dir: Path, edit_label) -> None:
    label = write_product(tmp_path, fixtures_dir, edit_label, LINES, SAMPLES, image=None)
    with pytest.raises(ImageError, match=rf"image missing: .*{PRODUCT}.img"):
        OhrcImage.open(label)


def test_md5(tmp_path: Path, fixtures_dir: Path, edit_label, small) -> None:
    OhrcImage.open(small[0], verify_md5=True).close()
    label = write_product(
        tmp_path,
        fixtures_dir,
        edit_label,
        LINES,
        SAMPLES,
        image=ramp().tobytes(),
        md5_checksum="0" * 32,
    )
    OhrcImage.open(label).close()  # not verified unless asked
    with pytest.raises(ImageError, match=r"MD5 [0-9a-f]{32} differs from the label's 0{32}"):
        OhrcImage.open(label, verify_md5=True)


def test_unsupported_data_type(tmp_path: Path, fixtures_dir: Path, edit_label) -> None:
    label = write_product(
        tmp_path, fixtures_dir, edit_label, LINES, SAMPLES, "ComplexMSB16", image=ramp().tobytes()
    )
    with pytest.raises(ImageError, match=r"data type 'ComplexMSB16' is not supported"):
        OhrcImage.open(label)


def test_isis_label_names_no_image_file(fixtures_dir: Path) -> None:
    label = read_label(fixtures_dir / "ch2_ohr_nrp_20251109T1108358871_d_img_d18_isis.lbl")
    with pytest.raises(ImageError, match=r"the label names no image file \(isis label\)"):
        OhrcImage.open(label)


def _peak_rss_bytes() -> int:
    """Peak resident set size of this process (ru_maxrss is KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak if sys.platform == "darwin" else peak * 1024


def test_full_size_window_costs_memory_of_the_window(
    tmp_path: Path, fixtures_dir: Path, edit_label
) -> None:
    lines, samples = 100000, 12000
    label = write_product(
        tmp_path,
        fixtures_dir,
        edit_label,
        lines,
        samples,
        image=b"",
        file_size=str(lines * samples),
    )
    x, y = 5000, 50000
    with (tmp_path / f"{PRODUCT}.img").open("r+b") as stream:
        stream.truncate(lines * samples)  # sparse: no disk blocks, reads as zeros
        stream.seek((y + 3) * samples + x + 7)
        stream.write(b"\xc8")
    rss_before = _peak_rss_bytes()
    tracemalloc.start()
    try:
        with OhrcImage.open(label) as image:
            window = image.read_window(x, y, 512, 512)
        _, traced_peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert window.shape == (512, 512)
    assert window[3, 7] == 200 and int(window.sum()) == 200
    assert traced_peak < 64 * MB
    assert _peak_rss_bytes() - rss_before < 64 * MB
