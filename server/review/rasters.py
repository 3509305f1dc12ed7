"""Facts about the DEM rasters under review, cached per file version, and whole-raster reads
at a reduced resolution (GDAL picks the overview of a COG).

A file version (``server.core.datasets.FileVersion``: path, modification time, size, inode)
changes when a stage run again rewrites a DEM, so it gets new facts; rasters are read
through the datasets each thread keeps open (``server.core.datasets.open_raster``).
Heights are metres above the 1737.4 km sphere, NaN for no-data; grids are north-up in the
raster's own map CRS (metres).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import rasterio
from affine import Affine
from pyproj import CRS
from rasterio.enums import Resampling

from pipeline.formats.dtm import read_dtm_info, row_windows
from pipeline.formats.raster import Grid
from pipeline.geometry.geodesy import LonLatBox
from server.core.datasets import FileVersion, open_raster


class ReviewError(ValueError):
    """A review request these rasters cannot answer (the API answers 422 with the text)."""


@dataclass(frozen=True)
class DemInfo:
    """What the review shows about a DEM: its grid, CRS as a PROJ string, bounds (left,
    bottom, right, top; m), lon/lat box (0..360 east), height range (m), no-data share."""

    grid: Grid
    crs_proj: str
    bounds: tuple[float, float, float, float]
    lonlat: LonLatBox
    height_min_m: float
    height_max_m: float
    nodata_fraction: float


def grid_of(path: Path | str) -> Grid:
    """The raster's grid (cached per file version)."""
    return _grid(FileVersion.of(path))


@lru_cache(maxsize=1024)
def _grid(version: FileVersion) -> Grid:
    return Grid.of(version.path)


def dem_info(path: Path | str) -> DemInfo:
    """The DEM's facts (cached per file version); DtmError when the raster has no lunar
    metric CRS (``pipeline.formats.dtm.read_dtm_info``'s checks)."""
    return _dem_info(FileVersion.of(path))


@lru_cache(maxsize=256)
def _dem_info(version: FileVersion) -> DemInfo:
    info = read_dtm_info(version.path)
    low, high = height_range(version.path)
    return DemInfo(
        _grid(version),
        proj_string(info.crs_wkt),
        info.bounds,
        info.lonlat,
        low,
        high,
        info.nodata_fraction,
    )


def proj_string(wkt: str) -> str:
    """The PROJ string of a CRS (pyproj's warning that PROJ strings are lossy silenced:
    the WKT stays the reference)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return CRS.from_wkt(wkt).to_proj4()


def with_nan(data: np.ndarray, nodata: float | None) -> np.ndarray:
    """A plain read as float64 heights, NaN at the no-data value and non-finite values."""
    heights = data.astype(np.float64)
    if nodata is not None:
        heights[data == nodata] = np.nan
    heights[~np.isfinite(heights)] = np.nan
    return heights


def height_range(path: Path | str) -> tuple[float, float]:
    """Lowest and highest valid height (m), scanned window by window (NaN, NaN if none)."""
    low, high = np.inf, -np.inf
    with rasterio.open(path) as src:
        for window in row_windows(src):
            heights = with_nan(src.read(1, window=window), src.nodata)
            if np.isfinite(heights).any():
                low, high = min(low, np.nanmin(heights)), max(high, np.nanmax(heights))
    return (float(low), float(high)) if low <= high else (float("nan"), float("nan"))


def reduced_shape(width: int, height: int, side: int) -> tuple[int, int]:
    """(rows, cols) of a raster of width x height cells shrunk by one factor so that its
    longest side is at most ``side`` (never enlarged)."""
    factor = max(1.0, max(width, height) / side)
    return max(1, round(height / factor)), max(1, round(width / factor))


def reduced_grid(grid: Grid, shape: tuple[int, int]) -> Grid:
    """The grid covering the same extent as ``grid`` with ``shape`` (rows, cols) cells."""
    scale = Affine.scale(grid.shape[1] / shape[1], grid.shape[0] / shape[0])
    return Grid(grid.transform @ scale, shape, grid.crs)


def read_reduced(path: Path | str, shape: tuple[int, int]) -> tuple[np.ndarray, Grid]:
    """The whole first band averaged down to ``shape`` (rows, cols), NaN for no-data, and
    the grid of the result (its cells are the averaged blocks)."""
    src = open_raster(path)
    data = src.read(1, out_shape=shape, resampling=Resampling.average)
    return with_nan(data, src.nodata), reduced_grid(grid_of(path), shape)
