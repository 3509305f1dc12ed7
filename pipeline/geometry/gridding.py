"""Points onto a north-up map grid: inverse-distance-weighted splatting (``splat``: the
grid stage's tiles, ``pipeline.stages.tiled_grid``, and coregistration's moved DEMs) on a
grid aligned to multiples of the posting (``grid_for``).

Each cell takes the inverse-distance-weighted mean of the points within the search radius
of its centre; cells with none are no-data. Rasters are Cloud Optimised GeoTIFFs in the
local stereographic frame of the cloud's median (docs/architecture.md, Conventions).
"""

from __future__ import annotations

import numba
import numpy as np
from affine import Affine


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
