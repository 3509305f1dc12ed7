"""Where a DEM's voids come from: cast shadow in the left image, or stereo itself (occlusion
at a large B/H, matching failures, rejected shadow-edge matches).

A void cell of the grid stage's DEM (which is still in the adjusted cameras' frame) is
given the height of its nearest valid cell, projected into the left image through the
adjusted left camera, and counted as a shadow void when the stereo stage's matching window
there holds a shadow pixel (at or below the shadow threshold of pipeline.matching.shadow_edges):
such windows cannot be matched reliably, and the shadow-edge filter rejects those that
disagree with their lit neighbours. Counting only the shadow pixels themselves would call
the rejected band around each shadow a stereo failure. At most ``MAX_SAMPLES`` void cells are
projected (every k-th in row-major order); the shares are those of the sample. Fractions
are of the DEM's footprint (the convex hull of its valid cells, as pipeline.stages.validate).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import rasterio
from pyproj import Transformer
from scipy import ndimage

from pipeline.camera.surface import MOON_LONLAT
from pipeline.formats.raster import Grid, footprint_void_fraction, read_dem, valid_footprint
from pipeline.geometry.geodesy import lonlat_to_xyz
from pipeline.matching.shadow_edges import normalised_threshold, touches
from pipeline.stage import read_finished
from pipeline.stages.cameras import adjusted_cameras
from pipeline.stages.chips import crop_windows, read_chip

MAX_SAMPLES = 20_000
"""Most void cells projected into the left image."""


def void_causes(
    grid_dir: Path, crop_dir: Path, bundle_dir: Path, spec: dict[str, Any]
) -> dict[str, Any]:
    """``void_fraction`` of the grid DEM over its footprint (the convex hull of its valid
    cells), the share of its voids in the left image's cast shadows
    (``shadow_share``; the rest, voids seen outside the left chip included, are stereo
    voids) and the number of void cells projected (``void_samples``)."""
    heights, grid = read_dem(Path(grid_dir) / "dem.tif")
    valid = np.isfinite(heights)
    inside = valid_footprint(valid)
    rows, cols = np.nonzero(inside & ~valid)
    fraction = footprint_void_fraction(valid, inside)
    if rows.size == 0:
        return {"void_fraction": 0.0, "shadow_share": 0.0, "void_samples": 0}
    step = max(1, int(np.ceil(rows.size / MAX_SAMPLES)))
    rows, cols = rows[::step], cols[::step]
    shadow = in_left_shadow(rows, cols, heights, grid, crop_dir, bundle_dir, spec)
    return {
        "void_fraction": fraction,
        "shadow_share": float(shadow.mean()),
        "void_samples": int(rows.size),
    }


def split(void_fraction: float, causes: dict[str, Any]) -> dict[str, float]:
    """A DEM's void fraction split by the shadow share of ``void_causes`` (of the DEM it was
    gridded from: align regrids the same points, so the causes carry over)."""
    share = float(causes["shadow_share"])
    return {
        "void_fraction_shadow": void_fraction * share,
        "void_fraction_stereo": void_fraction * (1.0 - share),
    }


def in_left_shadow(
    rows: np.ndarray,
    cols: np.ndarray,
    heights: np.ndarray,
    grid: Grid,
    crop_dir: Path,
    bundle_dir: Path,
    spec: dict[str, Any],
) -> np.ndarray:
    """Whether each DEM cell (rows, cols), at its nearest valid cell's height, falls where
    the left chip's matching window (``ncc_radius``) holds a shadow pixel (False outside
    the chip)."""
    _, nearest = ndimage.distance_transform_edt(~np.isfinite(heights), return_indices=True)
    h = heights[nearest[0][rows, cols], nearest[1][rows, cols]]
    chip = read_chip(Path(crop_dir) / "left.tif")
    col, row, seen = left_chip_pixels(rows, cols, h, grid, crop_dir, bundle_dir, spec, chip.shape)
    dark = normalised_threshold(read_finished(Path(crop_dir))["figures"]["chips"]["left"])
    near_shadow = touches(np.nan_to_num(chip, nan=1.0) <= dark, spec["ncc_radius"])
    shadow = np.zeros(rows.size, bool)
    shadow[seen] = near_shadow[row[seen], col[seen]]
    return shadow


def left_chip_pixels(
    rows: np.ndarray,
    cols: np.ndarray,
    heights: np.ndarray,
    grid: Grid,
    crop_dir: Path,
    bundle_dir: Path,
    spec: dict[str, Any],
    shape: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The left chip pixel (col, row) nearest to where the adjusted left camera sees each
    DEM cell centre (rows, cols) at ``heights`` (m above the sphere), and whether it lies
    inside a chip of ``shape``."""
    x, y = rasterio.transform.xy(grid.transform, rows, cols)
    lon, lat = Transformer.from_crs(grid.crs, MOON_LONLAT, always_xy=True).transform(
        np.asarray(x), np.asarray(y)
    )
    camera = adjusted_cameras(Path(bundle_dir), spec)[0]
    line, sample = camera.ground_to_image(lonlat_to_xyz(lon, lat, heights))
    chip_x, chip_y = crop_windows(Path(crop_dir))["left"].to_chip(line, sample)
    col, row = np.rint(chip_x).astype(int), np.rint(chip_y).astype(int)
    seen = (row >= 0) & (col >= 0) & (row < shape[0]) & (col < shape[1])
    return col, row, seen
