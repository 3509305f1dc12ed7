"""Browse pyramids of OHRC images: what the image viewers' tiles are read from.

``<data dir>/browse/<product id>.tif`` is a tiled uint8 GeoTIFF in image pixel space (no
CRS; identity transform: x = sample, y = line, pixel edges at whole numbers) with internal
overviews of factors 2, 4, ... 2**Z, Z = ``max_zoom``, the first whose level fits in one
256-pixel tile. It is written band by band from the image (never the whole strip in memory),
padded right and down to a multiple of 2**Z by repeating the last column and row, so that
every overview pixel averages exactly a 2**k block of image pixels (GDAL's AVERAGE
resampling); the padding is never shown (tiles mask it out). Beside it,
``<product id>.json`` records the image it was built from (path, size, mtime), the pyramid
version and the contrast stretch: the 2nd and 98th percentile DN of a sample of rows (at
most ``STRETCH_SAMPLE_ROWS``, evenly spaced).

A pyramid is rebuilt only when the image's catalog stamp or ``VERSION`` changes. Builds of
one product are serialised within a process; the files are replaced atomically.

Paths (``server.core.paths``): the image is the file the label names inside the label's folder
(``resolve_relative``: no ``..``, absolute path or link leading out of it), and the pyramid
files lie directly in the browse folder, named by the product id, and stay inside it once
links are resolved; anything else is an ImageError saying why.
"""

from __future__ import annotations

import hashlib
import json
import threading
import warnings
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
from affine import Affine
from rasterio.enums import Resampling
from rasterio.errors import NotGeoreferencedWarning

from pipeline.errors import ImageError
from pipeline.fileio import atomic_path, write_json
from pipeline.formats.image import OhrcImage
from pipeline.formats.label import ProductLabel
from pipeline.formats.pds4 import read_label
from server.core.models import Product
from server.core.paths import PathRefused, check_path_text, is_inside, resolve_relative

VERSION = 1
TILE_SIZE = 256
BAND_ROWS = 1024
"""Image rows read and written at a time (12 MB for a 12000-sample OHRC strip)."""
STRETCH_SAMPLE_ROWS = 512
STRETCH_PERCENTILES = (2.0, 98.0)
_GDAL_OPTIONS = dict(GDAL_TIFF_OVR_BLOCKSIZE=TILE_SIZE, COMPRESS_OVERVIEW="ZSTD")
_build_locks: defaultdict[str, threading.Lock] = defaultdict(threading.Lock)
_locks_guard = threading.Lock()


@dataclass(frozen=True)
class Pyramid:
    """A built pyramid: its file, the image size (samples, lines), the highest zoom, the
    default stretch (DN) and a key that changes whenever the pyramid does (for ETags)."""

    path: Path
    width: int
    height: int
    max_zoom: int
    low: float
    high: float
    key: str


def max_zoom(width: int, height: int) -> int:
    """Z = ceil(log2(max(width, height) / TILE_SIZE)), at least 0: zoom Z shows image
    pixels one to one, zoom 0 fits the image in one tile."""
    zoom = 0
    while TILE_SIZE << zoom < max(width, height):
        zoom += 1
    return zoom


def padded_size(width: int, height: int) -> tuple[int, int]:
    """The pyramid's full-resolution size: the image's, rounded up to a multiple of
    2**max_zoom."""
    block = 2 ** max_zoom(width, height)
    return -(-width // block) * block, -(-height // block) * block


def browse_folder(data_dir: Path) -> Path:
    """The folder of the pyramids in the data directory."""
    return data_dir / "browse"


def pyramid_paths(browse_dir: Path, product_id: str) -> tuple[Path, Path]:
    """The pyramid GeoTIFF and its JSON sidecar, directly in ``browse_dir``; ImageError
    unless the product id is a plain file name (``server.core.paths.check_path_text``, no
    separator) and neither file is a link leading out of ``browse_dir``."""
    files = browse_dir / f"{product_id}.tif", browse_dir / f"{product_id}.json"
    root = browse_dir.resolve()
    for path in files:
        try:
            check_path_text(path.name, "product id")
        except PathRefused as exc:
            raise ImageError(f"{exc}: it cannot name a browse file") from None
        if path.parent != browse_dir or not is_inside(path.resolve(), [root]):
            raise ImageError(
                f"product id {product_id!r} cannot name a browse file in "
                f"{browse_dir} (a path, or a link leading out of it)"
            )
    return files


def check_image_file(label: ProductLabel) -> None:
    """ImageError unless the image file the label names lies inside the label's folder
    once links are resolved (``server.core.paths.resolve_relative``) and exists."""
    folder = label.label_path.parent
    try:
        resolve_relative(label.file_name or "", folder, (folder,), "image file")
    except PathRefused as exc:
        raise ImageError(
            f"product {label.product_id}: {exc}: browse tiles read only the image beside its label"
        ) from None


def current_pyramid(row: Product, browse_dir: Path) -> Pyramid | None:
    """The product's pyramid when it is built for the catalogued image, else None (nothing
    is read but the pyramid's sidecar). ImageError for a product without its image or with
    an image that is not 8-bit."""
    if row.image_status != "ok" or row.image_path is None:
        raise ImageError(
            f"product {row.id} has no image ({row.image_status}): there is "
            f"nothing to show; put its IMG beside {row.label_path} and ingest it"
        )
    if row.data_type != "UnsignedByte":
        raise ImageError(
            f"product {row.id}: browse tiles need 8-bit (UnsignedByte) images, not {row.data_type}"
        )
    return _load(*pyramid_paths(browse_dir, row.id), _stamp(row))


def ensure_pyramid(row: Product, browse_dir: Path, label_path: Path) -> Pyramid:
    """The product's pyramid, built first when missing or stale from the image that the
    label at ``label_path`` names (a path the caller has checked may be read). Raises
    ImageError as ``current_pyramid`` does."""
    pyramid = current_pyramid(row, browse_dir)
    if pyramid is not None:
        return pyramid
    tif, sidecar = pyramid_paths(browse_dir, row.id)
    stamp = _stamp(row)
    with _lock(row.id):
        pyramid = _load(tif, sidecar, stamp)
        if pyramid is None:
            label = read_label(label_path)
            browse_dir.mkdir(parents=True, exist_ok=True)
            low, high = build_pyramid(label, tif)
            write_json(
                {
                    "stamp": stamp,
                    "width": label.samples,
                    "height": label.lines,
                    "max_zoom": max_zoom(label.samples, label.lines),
                    "stretch": {"low": low, "high": high},
                },
                sidecar,
            )
            pyramid = _load(tif, sidecar, stamp)
    if pyramid is None:
        raise ImageError(
            f"product {row.id}: the browse pyramid just built in {tif.parent} cannot be read back"
        )
    return pyramid


def _stamp(row: Product) -> dict:
    """What the pyramid depends on: the catalogued image file and the pyramid version."""
    return {
        "version": VERSION,
        "image_path": row.image_path,
        "size": row.image_size,
        "mtime_ns": row.image_mtime_ns,
        "lines": row.lines,
        "samples": row.samples,
        "offset_bytes": row.offset_bytes,
    }


def _load(tif: Path, sidecar: Path, stamp: dict) -> Pyramid | None:
    """The pyramid described by the sidecar if it was built for ``stamp``, else None."""
    try:
        meta = json.loads(sidecar.read_text())
    except (OSError, ValueError):
        return None
    if meta.get("stamp") != stamp or not tif.is_file():
        return None
    key = hashlib.sha1(json.dumps(stamp, sort_keys=True).encode()).hexdigest()[:16]
    return Pyramid(
        tif,
        meta["width"],
        meta["height"],
        meta["max_zoom"],
        meta["stretch"]["low"],
        meta["stretch"]["high"],
        key,
    )


def _lock(product_id: str) -> threading.Lock:
    with _locks_guard:
        return _build_locks[product_id]


def build_pyramid(label: ProductLabel, path: Path) -> tuple[float, float]:
    """Write the pyramid of the label's 8-bit image to ``path`` (atomically), reading the
    image BAND_ROWS rows at a time; return the stretch (DN): the 2nd and 98th percentile of
    the sampled rows, the second raised to the first + 1 if need be. ImageError for an
    image outside the label's folder (``check_image_file``)."""
    check_image_file(label)
    samples, lines = label.samples, label.lines
    width, height = padded_size(samples, lines)
    step = max(1, -(-lines // STRETCH_SAMPLE_ROWS))
    histogram = np.zeros(256, np.int64)
    profile = dict(
        driver="GTiff",
        width=width,
        height=height,
        count=1,
        dtype="uint8",
        transform=Affine.identity(),
        tiled=True,
        blockxsize=TILE_SIZE,
        blockysize=TILE_SIZE,
        compress="zstd",
        zstd_level=1,
        bigtiff="IF_SAFER",
    )
    with (
        OhrcImage.open(label) as image,
        atomic_path(path) as temporary,
        rasterio.Env(**_GDAL_OPTIONS),
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(temporary, "w", **profile) as dst:
            for top in range(0, height, BAND_ROWS):
                rows = min(BAND_ROWS, height - top)
                band = _padded_band(image, top, rows, width)
                real = band[: max(0, min(rows, lines - top))]
                histogram += np.bincount(real[(-top) % step :: step].ravel(), minlength=256)
                dst.write(band, 1, window=rasterio.windows.Window(0, top, width, rows))
            factors = [2**k for k in range(1, max_zoom(samples, lines) + 1)]
            if factors:
                dst.build_overviews(factors, Resampling.average)
    low, high = (percentile_dn(histogram, p) for p in STRETCH_PERCENTILES)
    return low, max(high, low + 1.0)  # a uniform image still gets a usable stretch


def _padded_band(image: OhrcImage, top: int, rows: int, width: int) -> np.ndarray:
    """Rows top .. top + rows of the padded image (rows, width): past the last image row
    or column, the last one repeated."""
    lines, samples = image.shape
    if top < lines:
        real = image.read_window(0, top, samples, min(rows, lines - top))
    else:
        real = image.read_window(0, lines - 1, samples, 1)
    return np.pad(real, ((0, rows - len(real)), (0, width - samples)), mode="edge")


def percentile_dn(histogram: np.ndarray, percent: float) -> float:
    """The smallest DN at or below which ``percent`` % of the counted pixels lie (numpy's
    "inverted_cdf" percentile of the pixels the histogram counts)."""
    cumulative = np.cumsum(histogram)
    count = max(percent / 100.0 * cumulative[-1], 1)  # at least one pixel at or below
    return float(np.searchsorted(cumulative, count))
