"""One raster sampled on another's grid: a reference DTM on a DEM's tile or mesh grid, and
the difference scale that depends on it.

``warp_onto`` follows the profiles' convention (``pipeline.geometry.profile``): values are bilinear
between the raster's cell centres and a cell of the target grid is a gap (NaN) when any of
the four surrounding centres is no-data or outside. Only the window the grid covers is read,
averaged down to about the grid's cell size when that is coarser (GDAL uses the overviews),
and the target cell centres are mapped into the raster's CRS exactly at a lattice of every
LATTICE_STEP cells and bilinearly in between (the map projections here are smooth: the
error is far below a thousandth of a cell).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
from affine import Affine
from pyproj import Transformer
from rasterio.enums import Resampling
from rasterio.io import DatasetReader
from rasterio.windows import Window

from pipeline.formats.raster import Grid
from pipeline.geometry.profile import bilinear
from server.review.rasters import (
    FileVersion,
    ReviewError,
    grid_of,
    open_raster,
    read_reduced,
    reduced_shape,
    with_nan,
)

LATTICE_STEP = 16
STATISTICS_SIDE = 1024
"""Longest side (cells) of the reduced read that per-DEM difference statistics use."""
DIFFERENCE_PERCENTILE = 98.0
"""The difference colour scale spans +/- this percentile of |DEM - reference|."""


@lru_cache(maxsize=256)
def same_crs(first: str, second: str) -> bool:
    """Whether two CRS texts name the same projection (cached: parsing WKT takes time)."""
    return Grid(Affine.identity(), (1, 1), first).same_crs(Grid(Affine.identity(), (1, 1), second))


@lru_cache(maxsize=64)
def transformer(source: str, target: str) -> Transformer:
    """A pyproj transformer between two CRSs, in (x, y) order (cached: building one takes
    milliseconds)."""
    return Transformer.from_crs(source, target, always_xy=True)


def lattice_axis(size: int, lattice: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every index 0 .. size - 1: the lattice positions below and above it and the
    linear weight of the one above (``lattice`` increasing, from 0 to size - 1)."""
    where = np.interp(np.arange(size), lattice, np.arange(len(lattice)))
    low = np.clip(np.floor(where).astype(np.intp), 0, max(len(lattice) - 2, 0))
    return low, np.minimum(low + 1, len(lattice) - 1), where - low


def from_lattice(values: np.ndarray, down: tuple, across: tuple) -> np.ndarray:
    """Values on a lattice (rows, cols of it) interpolated bilinearly onto every cell,
    one axis after the other (``lattice_axis`` of each axis)."""
    low, high, weight = across
    along = values[:, low] * (1.0 - weight) + values[:, high] * weight
    low, high, weight = down
    return along[low] * (1.0 - weight)[:, None] + along[high] * weight[:, None]


def source_points(grid: Grid, crs: str) -> tuple[np.ndarray, np.ndarray]:
    """Map (x, y) in ``crs`` of every cell centre of ``grid``, each of grid.shape."""
    if same_crs(grid.crs, crs):
        return grid.centres()
    rows, cols = grid.shape
    lattice_rows = np.unique(np.append(np.arange(0, rows, LATTICE_STEP), rows - 1))
    lattice_cols = np.unique(np.append(np.arange(0, cols, LATTICE_STEP), cols - 1))
    c, r = np.meshgrid(lattice_cols + 0.5, lattice_rows + 0.5)
    # affine maps arrays of points too, though its overloads name only floats
    centres = grid.transform @ (c, r)
    x, y = transformer(grid.crs, crs).transform(*centres)
    down, across = lattice_axis(rows, lattice_rows), lattice_axis(cols, lattice_cols)
    return from_lattice(np.asarray(x), down, across), from_lattice(np.asarray(y), down, across)


def sample_points(src: DatasetReader, x: np.ndarray, y: np.ndarray, factor: int = 1) -> np.ndarray:
    """Bilinear values of band 1 at map points (x, y) of the raster's own CRS, NaN where
    any of the four surrounding cell centres is no-data or outside, read from the window
    the points span averaged by ``factor`` (cells of factor x factor source cells)."""
    col, row = ~src.transform @ (x, y)
    col, row = np.asarray(col) - 0.5, np.asarray(row) - 0.5  # centre-based indices
    out = np.full(np.shape(x), np.nan)
    inside = (col >= 0) & (row >= 0) & (col <= src.width - 1) & (row <= src.height - 1)
    if not inside.any():
        return out
    c0, r0 = int(np.floor(col[inside].min())), int(np.floor(row[inside].min()))
    c1 = min(int(np.floor(col[inside].max())) + 2, src.width)
    r1 = min(int(np.floor(row[inside].max())) + 2, src.height)
    shape = (-(-(r1 - r0) // factor), -(-(c1 - c0) // factor))
    data = with_nan(
        src.read(
            1,
            window=Window(c0, r0, c1 - c0, r1 - r0),
            out_shape=shape,
            resampling=Resampling.average,
        ),
        src.nodata,
    )
    scale_col, scale_row = (c1 - c0) / shape[1], (r1 - r0) / shape[0]
    at_col = np.clip((col[inside] + 0.5 - c0) / scale_col - 0.5, 0, shape[1] - 1)
    at_row = np.clip((row[inside] + 0.5 - r0) / scale_row - 0.5, 0, shape[0] - 1)
    out[inside] = bilinear(data, at_col, at_row)
    return out


def warp_onto(path: Path | str, grid: Grid) -> np.ndarray:
    """The raster's first band at the cell centres of ``grid`` (module docstring), NaN
    for gaps; shape grid.shape."""
    src = open_raster(path)
    x, y = source_points(grid, src.crs.to_wkt())
    return sample_points(src, x, y, max(1, int(abs(grid.transform.a) / abs(src.transform.a))))


def difference_limit(dem: Path | str, reference: Path | str) -> float:
    """The half-width (m) of the difference colour scale, fixed per DEM and reference so
    that every tile agrees: the DIFFERENCE_PERCENTILE of |DEM - reference| over the DEM
    read at STATISTICS_SIDE cells (the reference warped onto it). ReviewError when the
    two have no valid cell in common."""
    return _difference_limit(FileVersion.of(dem), FileVersion.of(reference))


@lru_cache(maxsize=256)
def _difference_limit(dem: FileVersion, reference: FileVersion) -> float:
    grid = grid_of(dem.path)
    heights, reduced = read_reduced(
        dem.path, reduced_shape(grid.shape[1], grid.shape[0], STATISTICS_SIDE)
    )
    difference = heights - warp_onto(reference.path, reduced)
    finite = np.abs(difference[np.isfinite(difference)])
    if finite.size == 0:
        raise ReviewError(
            f"the DEM and the reference {Path(reference.path).name} have no "
            "valid cell in common: choose a reference that covers the DEM"
        )
    return max(float(np.percentile(finite, DIFFERENCE_PERCENTILE)), 0.01)
