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
from rasterio.errors import NotGeoreferencedWarning

from pipeline.fileio import atomic_path
from pipeline.formats.product import Window
from pipeline.stage import read_finished


def write_chip(chip: np.ndarray, path: Path) -> None:
    """A float32 image in chip pixels (no georeferencing), as a tiled GeoTIFF."""
    with atomic_path(path) as temporary, warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(
            temporary,
            "w",
            driver="GTiff",
            width=chip.shape[1],
            height=chip.shape[0],
            count=1,
            dtype="float32",
            tiled=True,
            compress="zstd",
        ) as dst:
            dst.write(chip, 1)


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
