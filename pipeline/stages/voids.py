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

Memory (docs/architecture.md, Tiles): the DEM is read by bands of rows (its footprint, void
count and sampled void cells), the nearest valid cell is searched on the DEM averaged onto
at most ``FIT_CELLS`` cells (the DEM itself when smaller: a larger DEM's voids take the
height of the nearest valid averaged cell), and the left chip's shadows are dilated by
bands of rows grown by the matching window's radius, so that memory does not grow with the
DEM or the chip.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import rasterio
from pyproj import Transformer
from scipy import ndimage

from pipeline.camera.surface import MOON_LONLAT
from pipeline.formats import raster
from pipeline.formats.raster import Footprint, Grid, dem_bands, read_dem
from pipeline.geometry.geodesy import lonlat_to_xyz
from pipeline.matching.shadow_edges import normalised_threshold, touches
from pipeline.stage import read_finished
from pipeline.stages.cameras import adjusted_cameras
from pipeline.stages.chips import chip_shape, crop_windows, read_chip_window
from pipeline.stages.dems import FIT_CELLS

MAX_SAMPLES = 20_000
"""Most void cells projected into the left image."""


def void_causes(
    grid_dir: Path, crop_dir: Path, bundle_dir: Path, spec: dict[str, Any]
) -> dict[str, Any]:
    """``void_fraction`` of the grid DEM over its footprint (the convex hull of its valid
    cells), the share of its voids in the left image's cast shadows
    (``shadow_share``; the rest, voids seen outside the left chip included, are stereo
    voids) and the number of void cells projected (``void_samples``)."""
    dem = Path(grid_dir) / "dem.tif"
    footprint = Footprint()
    for row, _, heights in dem_bands(dem):
        footprint.add(row, np.isfinite(heights))
    inside = voids = 0
    for row, _, heights in dem_bands(dem):
        valid = np.isfinite(heights)
        mask = footprint.mask(row, valid)
        inside, voids = inside + int(mask.sum()), voids + int((mask & ~valid).sum())
    if voids == 0:
        return {"void_fraction": 0.0, "shadow_share": 0.0, "void_samples": 0}
    rows, cols = sampled_voids(dem, footprint, max(1, int(np.ceil(voids / MAX_SAMPLES))))
    shadow = in_left_shadow(rows, cols, dem, crop_dir, bundle_dir, spec)
    return {
        "void_fraction": voids / inside,
        "shadow_share": float(shadow.mean()),
        "void_samples": int(rows.size),
    }


def sampled_voids(dem: Path, footprint: Footprint, step: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of every ``step``-th void cell inside the footprint, in row-major
    order, read by bands."""
    rows, cols, seen = [], [], 0
    for row, _, heights in dem_bands(dem):
        valid = np.isfinite(heights)
        r, c = np.nonzero(footprint.mask(row, valid) & ~valid)
        keep = np.s_[(-seen) % step :: step]
        rows.append(r[keep] + row)
        cols.append(c[keep])
        seen += r.size
    return np.concatenate(rows), np.concatenate(cols)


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
    dem: Path,
    crop_dir: Path,
    bundle_dir: Path,
    spec: dict[str, Any],
) -> np.ndarray:
    """Whether each cell (rows, cols) of the DEM file, at its nearest valid cell's height
    (``nearest_heights``), falls where the left chip's matching window (``ncc_radius``)
    holds a shadow pixel (False outside the chip)."""
    h, grid = nearest_heights(dem, rows, cols)
    shape = chip_shape(Path(crop_dir) / "left.tif")
    col, row, seen = left_chip_pixels(rows, cols, h, grid, crop_dir, bundle_dir, spec, shape)
    dark = normalised_threshold(read_finished(Path(crop_dir))["figures"]["chips"]["left"])
    shadow = np.zeros(rows.size, bool)
    shadow[seen] = near_shadow(Path(crop_dir) / "left.tif", row[seen], col[seen], dark, spec)
    return shadow


def nearest_heights(dem: Path, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, Grid]:
    """The height (m) of the valid cell nearest to each cell (rows, cols) of a DEM file,
    searched on the DEM averaged onto at most ``FIT_CELLS`` cells (module docstring); and
    the DEM's grid."""
    grid = Grid.of(dem)
    heights, coarse = read_dem(dem, FIT_CELLS)
    x, y = rasterio.transform.xy(grid.transform, rows, cols)
    col, row = ~coarse.transform @ (np.asarray(x), np.asarray(y))
    row = np.clip(np.floor(row).astype(int), 0, coarse.shape[0] - 1)
    col = np.clip(np.floor(col).astype(int), 0, coarse.shape[1] - 1)
    _, nearest = ndimage.distance_transform_edt(~np.isfinite(heights), return_indices=True)
    return heights[nearest[0][row, col], nearest[1][row, col]], grid


def near_shadow(
    chip: Path, rows: np.ndarray, cols: np.ndarray, dark: float, spec: dict[str, Any]
) -> np.ndarray:
    """Whether the matching window (``ncc_radius``) about each chip pixel (rows, cols)
    holds a pixel at or below ``dark`` (no data counts as lit), by bands of chip rows grown
    by the radius."""
    radius = spec["ncc_radius"]
    height, width = chip_shape(chip)
    out = np.zeros(rows.size, bool)
    step = max(1, raster.BAND_CELLS // width)
    for top in range(0, height, step):
        inside = np.flatnonzero((rows >= top) & (rows < top + step))
        if inside.size == 0:
            continue
        first, last = max(top - radius, 0), min(top + step + radius, height)
        band = read_chip_window(chip, (0, first, width, last))
        near = touches(np.nan_to_num(band, nan=1.0) <= dark, radius)
        out[inside] = near[rows[inside] - first, cols[inside]]
    return out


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
