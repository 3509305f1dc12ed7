"""The crop stage's chips as the stages after it read them: chip files (float32 GeoTIFFs in
chip pixels, no georeferencing) and the windows they were cut from.

Chips keep the full-image camera: chip pixel (col, row) is image pixel (x + col, y + row)
of the window <x, y, width, height> (``pipeline.formats.product.Window``).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import rasterio
from rasterio.enums import Resampling
from rasterio.errors import NotGeoreferencedWarning

from pipeline.fileio import atomic_path
from pipeline.formats.product import Window
from pipeline.stage import read_finished


def write_chip(chip: np.ndarray, path: Path) -> None:
    """A float32 image in chip pixels (no georeferencing), as a tiled GeoTIFF."""
    with ChipWriter(path, chip.shape) as writer:
        writer.write(0, chip)


ZSTD_LEVEL = 1
"""ZSTD's level in chip files (``ChipWriter``)."""


class ChipWriter:
    """A chip file (float32 tiled GeoTIFF, no georeferencing) written by bands of rows,
    under a temporary name renamed to ``path`` when the block ends without error.

    Compressed by ZSTD at its fastest level (``ZSTD_LEVEL``): a strip preset chip of
    6 144 x 4 096 px took 2.0 s to write at GDAL's default level (9, 28 MB) and 0.45 s at
    level 1 (39 MB), a tile's disparity 0.21 against 0.06 s at the same size; with the
    floating-point predictor the files were larger, 72 and 11 MB (2026-12-25)."""

    def __init__(self, path: Path, shape: tuple[int, int]) -> None:
        self.path, self.shape = Path(path), shape

    def __enter__(self) -> ChipWriter:
        self._atomic = atomic_path(self.path)
        temporary = self._atomic.__enter__()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            self.dataset = rasterio.open(
                temporary,
                "w",
                driver="GTiff",
                width=self.shape[1],
                height=self.shape[0],
                count=1,
                dtype="float32",
                tiled=True,
                compress="zstd",
                zstd_level=ZSTD_LEVEL,
                BIGTIFF="IF_SAFER",
            )
        return self

    def write(self, row: int, band: np.ndarray) -> None:
        """Chip rows ``row`` .. ``row + len(band)``."""
        self.dataset.write(band, 1, window=((row, row + band.shape[0]), (0, band.shape[1])))

    def __exit__(self, kind, value, traceback) -> None:  # noqa: ANN001
        self.dataset.close()
        self._atomic.__exit__(kind, value, traceback)


def read_chip(path: Path) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(path) as src:
            return src.read(1)


def read_chip_window(path: Path, box: tuple[int, ...]) -> np.ndarray:
    """The part (x0, y0, x1, y1: chip px, end exclusive) of a chip file."""
    x0, y0, x1, y1 = box
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(path) as src:
            return src.read(1, window=((y0, y1), (x0, x1)))


def read_chip_decimated(path: Path, factor: int) -> np.ndarray:
    """A chip file averaged over ``factor`` x ``factor`` blocks (GDAL's average resampling,
    reading no more than the result's memory)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(path) as src:
            shape = (max(1, src.height // factor), max(1, src.width // factor))
            return src.read(1, out_shape=shape, resampling=Resampling.average)


def chip_shape(path: Path) -> tuple[int, int]:
    """(height, width) of a chip file."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(path) as src:
            return src.height, src.width


def crop_windows(crop_dir: Path) -> dict[str, Window]:
    """The windows a finished crop stage used, by image ("left", "right")."""
    figures = read_finished(crop_dir)["figures"]
    return {name: Window.of(figures[f"{name}_window"]) for name in ("left", "right")}
