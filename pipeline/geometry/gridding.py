"""Body-fixed points onto a north-up map grid: inverse-distance-weighted splatting
(``splat``) on a grid aligned to multiples of the posting (``grid_for``), and the grid
stage's rasters of a triangulated cloud (``grid_points``: used by the grid stage and by
align's regridding and re-pass; coregistration grids moved DEMs with ``splat`` too).

Each cell takes the inverse-distance-weighted mean of the points within the search radius
of its centre; cells with none are no-data. Rasters are Cloud Optimised GeoTIFFs in the
local stereographic frame of the cloud's median (docs/architecture.md, Conventions).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numba
import numpy as np
from affine import Affine

from pipeline.errors import OhrcError
from pipeline.formats.raster import NODATA, write_cog
from pipeline.geometry.geodesy import LocalFrame, local_crs, xyz_to_lonlat


def grid_points(
    xyz: np.ndarray,
    error: np.ndarray,
    intensity: np.ndarray,
    posting: float,
    radius: float,
    out: Path,
) -> dict:
    """Grid body-fixed points ``xyz`` (N, 3, m) with their triangulation errors (m) and
    chip intensities (0..1) at ``posting`` m within ``radius`` m into ``out`` (dem.tif,
    error.tif, count.tif, ortho.tif, in the local stereographic frame of the cloud's
    median); return the figures."""
    if len(xyz) == 0:
        raise OhrcError(
            "no points to grid: the stereo stage found no valid disparity "
            "(check its valid_fraction; try a larger ncc_radius or a lower min_ncc)"
        )
    lon, lat, _ = xyz_to_lonlat(np.median(xyz, axis=0))
    frame = LocalFrame.at(float(lon), float(lat))
    x, y, h = frame.to_local(xyz)
    transform, shape = grid_for(x, y, posting)
    values = np.column_stack([h, error, intensity]).astype(np.float64)
    started = time.perf_counter()
    sums, weights, counts = splat(x, y, values, transform, shape, radius)
    splat_seconds = time.perf_counter() - started
    with np.errstate(invalid="ignore", divide="ignore"):
        means = sums / weights[..., None]
    empty = counts == 0
    crs = local_crs(float(lon), float(lat))
    dem = np.where(empty, NODATA, means[..., 0]).astype(np.float32)
    rasters = {
        "dem.tif": (dem, NODATA),
        "error.tif": (np.where(empty, NODATA, means[..., 1]).astype(np.float32), NODATA),
        "count.tif": (counts, None),
        "ortho.tif": (
            np.where(empty, 0, np.clip(means[..., 2] * 254 + 1, 1, 255)).astype(np.uint8),
            0,
        ),
    }
    with ThreadPoolExecutor(2) as pool:  # GDAL compresses outside the GIL
        for future in [
            pool.submit(write_cog, array, transform, crs, out / name, nodata)
            for name, (array, nodata) in rasters.items()
        ]:
            future.result()
    return {
        "posting_m": posting,
        "search_radius_m": radius,
        "crs": crs,
        "points_per_second": len(xyz) / splat_seconds,
        "size": [shape[1], shape[0]],
        "valid_fraction": float((~empty).mean()),
        "height_min_m": float(dem[~empty].min()),
        "height_max_m": float(dem[~empty].max()),
    }


def grid_for(x: np.ndarray, y: np.ndarray, posting: float) -> tuple[Affine, tuple[int, int]]:
    """North-up grid aligned to multiples of the posting that covers the points."""
    west, east = np.floor(x.min() / posting) * posting, np.ceil(x.max() / posting) * posting
    south, north = np.floor(y.min() / posting) * posting, np.ceil(y.max() / posting) * posting
    shape = (int(round((north - south) / posting)) + 1, int(round((east - west) / posting)) + 1)
    return Affine(posting, 0.0, west, 0.0, -posting, north), shape


def splat(
    x: np.ndarray,
    y: np.ndarray,
    values: np.ndarray,
    transform: Affine,
    shape: tuple[int, int],
    radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse-distance-weighted sums of ``values`` (N, k) per cell within ``radius`` of
    its centre: (sums (H, W, k), weights (H, W), counts (H, W)). A point at distance
    s <= radius (m) from a cell centre adds weight 1 / max(s, 0.05 posting) there.
    The points are split into SPLAT_CHUNKS runs splatted in parallel into their own
    accumulators, which are then added in order: the result does not depend on the
    number of threads."""
    posting = transform.a
    row = (transform.f - np.asarray(y, np.float64)) / posting - 0.5  # fractional cell row
    col = (np.asarray(x, np.float64) - transform.c) / posting - 0.5
    values = np.ascontiguousarray(values, np.float64)
    k = values.shape[1]
    acc = np.zeros((SPLAT_CHUNKS, *shape, k + 2))  # per cell: weighted sums, weight, count
    _splat(row, col, values, radius / posting, posting, acc)
    total = acc[0]
    for part in acc[1:]:
        total += part
    return total[..., :k], total[..., k], total[..., k + 1].astype(np.int32)


SPLAT_CHUNKS = 2
"""Runs of points splatted in parallel (each into its own accumulator grid)."""


@numba.njit(cache=True, parallel=True)
def _splat(row, col, values, reach, posting, acc):
    """Add each point (fractional cell row, column) with its values into acc[chunk] of
    its run: to every cell centre within ``reach`` cells, weight w = 1 / max(s, 0.05
    posting) with s the distance in metres; per cell w x values, w and 1 are summed."""
    chunks, rows, cols, m = acc.shape
    k = m - 2
    n = row.size
    reach2 = reach * reach
    for chunk in numba.prange(chunks):
        out = acc[chunk]
        for p in range(chunk * n // chunks, (chunk + 1) * n // chunks):
            r, c = row[p], col[p]
            for i in range(
                max(0, int(np.ceil(r - reach))), min(rows, int(np.floor(r + reach)) + 1)
            ):
                di2 = (i - r) ** 2
                if di2 > reach2:
                    continue
                half = np.sqrt(reach2 - di2)  # the cells of row i within reach
                for j in range(
                    max(0, int(np.ceil(c - half))), min(cols, int(np.floor(c + half)) + 1)
                ):
                    d2 = di2 + (j - c) ** 2  # squared distance in cells
                    w = 1.0 / (posting * np.sqrt(max(d2, 0.0025)))
                    cell = out[i, j]
                    for q in range(k):
                        cell[q] += w * values[p, q]
                    cell[k] += w
                    cell[k + 1] += 1.0
