"""Accuracy at the seams of a tiled job's DEM against the synthetic truth.

Each DEM cell is labelled with the tile whose points fell in it (the triangulate stage's
per-tile clouds); cells within ``SEAM_REACH`` cells of a boundary between two tiles' cells
are near a seam. The DEM's error (after the truth alignment of
``pipeline.synthetic.evaluate``) has its NMAD near seams and away from them, and the step of
the error between neighbouring cells is compared across seams and elsewhere: a visible seam
(a jump, which a hillshade shows) makes the first larger.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import rasterio
from pyproj import CRS, Transformer

from pipeline.camera.surface import MOON_LONLAT, DemSurface
from pipeline.constants import MOON_RADIUS_M
from pipeline.formats.raster import read_dem
from pipeline.geometry.geodesy import lonlat_to_xyz
from pipeline.stages.tiled_grid import to_map
from pipeline.stages.tiles import load_layout, tile_folder
from pipeline.synthetic.evaluate import truth_alignment

SEAM_REACH = 10
"""Cells from a seam counted as near it."""


def seam_errors(job_dir: Path, truth_dir: Path, reach: int = SEAM_REACH) -> dict[str, float]:
    """NMAD (m) of the DEM's error near the tiles' seams and away from them, their counts,
    and the mean absolute step of the error between neighbouring cells across seams and
    elsewhere (m) with their ratio."""
    job_dir = Path(job_dir)
    heights, grid = read_dem(job_dir / "60-grid" / "dem.tif")
    labels = tile_labels(job_dir / "50-triangulate", grid.transform, grid.crs, heights.shape)
    near = seam_mask(labels, reach)
    error = dem_error(heights, grid.transform, grid.crs, job_dir, Path(truth_dir))
    valid = np.isfinite(error)
    steps: dict[str, list[np.ndarray]] = {"across": [], "elsewhere": []}
    for axis in (0, 1):
        a, b = _neighbours(error, axis)
        la, lb = _neighbours(labels, axis)
        both = np.isfinite(a) & np.isfinite(b)
        across = both & (la != lb) & (la >= 0) & (lb >= 0)
        steps["across"].append(np.abs(a - b)[across])
        steps["elsewhere"].append(np.abs(a - b)[both & ~across])
    across, elsewhere = (float(np.mean(np.concatenate(v))) for v in steps.values())
    return {
        "near_nmad_m": _nmad(error[valid & near]),
        "away_nmad_m": _nmad(error[valid & ~near]),
        "near_cells": int((valid & near).sum()),
        "away_cells": int((valid & ~near).sum()),
        "step_across_m": across,
        "step_elsewhere_m": elsewhere,
        "step_ratio": across / elsewhere,
    }


def tile_labels(points_stage: Path, transform, crs: str, shape: tuple[int, int]) -> np.ndarray:  # noqa: ANN001 (affine.Affine)
    """The index of the tile whose points fell in each cell (-1: none); a cell two tiles'
    points fall in takes the later tile's."""
    labels = np.full(shape, -1, np.int16)
    inverse = ~transform
    for index, tile in enumerate(load_layout(points_stage)):
        with np.load(tile_folder(points_stage, tile) / "points.npz") as cloud:
            xyz = cloud["xyz"]
        if not len(xyz):
            continue
        points = to_map(xyz, crs)
        col, row = inverse @ (points[:, 0], points[:, 1])
        row, col = np.floor(row).astype(int), np.floor(col).astype(int)
        inside = (row >= 0) & (row < shape[0]) & (col >= 0) & (col < shape[1])
        labels[row[inside], col[inside]] = index
    return labels


def seam_mask(labels: np.ndarray, reach: int) -> np.ndarray:
    """Cells within ``reach`` cells (Chebyshev) of a boundary between two tiles' cells."""
    seams = np.zeros(labels.shape, np.uint8)
    for axis in (0, 1):
        a, b = _neighbours(labels, axis)
        step = (a != b) & (a >= 0) & (b >= 0)
        if axis == 0:
            seams[:-1] |= step
        else:
            seams[:, :-1] |= step
    kernel = np.ones((2 * reach + 1, 2 * reach + 1), np.uint8)
    return cv2.dilate(seams, kernel) > 0


def dem_error(
    heights: np.ndarray, transform, crs: str, job_dir: Path, truth_dir: Path
) -> np.ndarray:  # noqa: ANN001 (affine.Affine)
    """Per cell: the DEM's height minus the truth's under it after the truth alignment (m,
    NaN without data), by bands of rows."""
    rotation, translation = truth_alignment(job_dir, truth_dir)
    truth = DemSurface.from_raster(truth_dir / "truth_dem.tif")
    to_lonlat = Transformer.from_crs(CRS(crs), MOON_LONLAT, always_xy=True)
    error = np.full(heights.shape, np.nan, np.float32)
    band = max(1, 2_000_000 // heights.shape[1])
    for row in range(0, heights.shape[0], band):
        rows, cols = np.nonzero(np.isfinite(heights[row : row + band]))
        x, y = rasterio.transform.xy(transform, rows + row, cols)
        lon, lat = to_lonlat.transform(np.asarray(x), np.asarray(y))
        xyz = lonlat_to_xyz(lon, lat, heights[rows + row, cols])
        moved = xyz @ rotation.T + translation
        error[rows + row, cols] = (
            np.linalg.norm(moved, axis=1) - MOON_RADIUS_M - truth.height_at_xyz(moved)
        )
    return error


def _neighbours(array: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    if axis == 0:
        return array[:-1], array[1:]
    return array[:, :-1], array[:, 1:]


def _nmad(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return (
        float(1.4826 * np.median(np.abs(values - np.median(values))))
        if values.size
        else float("nan")
    )
