"""Stage grid: the point cloud onto a local stereographic grid (DESIGN 5).

Each cell takes the inverse-distance-weighted mean of the points within the search radius
of its centre; cells with none are no-data. Outputs Cloud Optimised GeoTIFFs: the DEM
(float32, metres above the 1737.4 km sphere), the mean triangulation error, the point
count, and an ortho image of the left chip.
"""
from __future__ import annotations

import time

import numba
import numpy as np
from affine import Affine

from pipeline.geodesy import LocalFrame, local_crs, xyz_to_lonlat
from pipeline.pds4 import read_label
from pipeline.raster import NODATA, write_cog
from pipeline.stage import StageContext

def run(context: StageContext) -> dict:
    cloud = np.load(context.inputs["triangulate"] / "points.npz")
    xyz, error, intensity = cloud["xyz"], cloud["error"], cloud["intensity"]
    if len(xyz) == 0:
        raise ValueError("no points to grid: the stereo stage found no valid disparity")
    lon, lat, _ = xyz_to_lonlat(np.median(xyz, axis=0))
    frame = LocalFrame.at(float(lon), float(lat))
    x, y, h = frame.to_local(xyz)
    posting = float(context.spec.get("posting_m") or default_posting(context.spec))
    radius = float(context.spec.get("search_radius_m") or 1.5 * posting)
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
    write_cog(dem, transform, crs, context.out / "dem.tif", NODATA)
    write_cog(np.where(empty, NODATA, means[..., 1]).astype(np.float32), transform, crs,
              context.out / "error.tif", NODATA)
    write_cog(counts.astype(np.int32), transform, crs, context.out / "count.tif", None)
    ortho = np.where(empty, 0, np.clip(means[..., 2] * 254 + 1, 1, 255)).astype(np.uint8)
    write_cog(ortho, transform, crs, context.out / "ortho.tif", 0)
    return {"posting_m": posting, "search_radius_m": radius, "crs": crs,
            "points_per_second": len(xyz) / splat_seconds,
            "size": [shape[1], shape[0]], "valid_fraction": float((~empty).mean()),
            "height_min_m": float(dem[~empty].min()), "height_max_m": float(dem[~empty].max())}


def default_posting(spec: dict) -> float:
    """The coarser of the two images' GSDs (label pixel resolution), 0.25 m if unknown."""
    resolutions = [read_label(spec[name]).pixel_resolution_m for name in ("left", "right")]
    return max((r for r in resolutions if r), default=0.25)


def grid_for(x: np.ndarray, y: np.ndarray, posting: float) -> tuple[Affine, tuple[int, int]]:
    """North-up grid aligned to multiples of the posting that covers the points."""
    west, east = np.floor(x.min() / posting) * posting, np.ceil(x.max() / posting) * posting
    south, north = np.floor(y.min() / posting) * posting, np.ceil(y.max() / posting) * posting
    shape = (int(round((north - south) / posting)) + 1, int(round((east - west) / posting)) + 1)
    return Affine(posting, 0.0, west, 0.0, -posting, north), shape


def splat(x: np.ndarray, y: np.ndarray, values: np.ndarray, transform: Affine,
          shape: tuple[int, int], radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse-distance-weighted sums of ``values`` (N, k) per cell within ``radius`` of
    its centre: (sums (H, W, k), weights (H, W), counts (H, W))."""
    return _splat(x, y, values, transform.c, transform.f, transform.a, shape[0], shape[1],
                  radius)


@numba.njit(cache=True)
def _splat(x, y, values, x0, y0, posting, rows, cols, radius):
    k = values.shape[1]
    sums = np.zeros((rows, cols, k))
    weights = np.zeros((rows, cols))
    counts = np.zeros((rows, cols), np.int32)
    reach = int(np.ceil(radius / posting))
    floor_distance = 0.05 * posting
    for p in range(x.size):
        col = (x[p] - x0) / posting - 0.5
        row = (y0 - y[p]) / posting - 0.5
        c0, r0 = int(np.floor(col)), int(np.floor(row))
        for i in range(max(0, r0 - reach + 1), min(rows, r0 + reach + 1)):
            for j in range(max(0, c0 - reach + 1), min(cols, c0 + reach + 1)):
                distance = posting * np.sqrt((i - row) ** 2 + (j - col) ** 2)
                if distance <= radius:
                    w = 1.0 / max(distance, floor_distance)
                    weights[i, j] += w
                    counts[i, j] += 1
                    for c in range(k):
                        sums[i, j, c] += w * values[p, c]
    return sums, weights, counts
