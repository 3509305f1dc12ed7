"""Accuracy of a stereo job's DEM against the synthetic truth.

The DEM is first moved by one best-fit rigid transform (rotation and translation) onto the
truth: found from the bundle's tie points, whose adjusted ground positions are paired with
the same image points triangulated by the truth cameras (Kabsch). What remains is the
stereo core's own error; the absolute geolocation is the align stage's job.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import rasterio
from pyproj import CRS, Transformer

from pipeline.camera import LinescanCamera, load_isd
from pipeline.camera.surface import MOON_LONLAT, DemSurface
from pipeline.constants import MOON_RADIUS_M
from pipeline.formats.pds4 import read_label
from pipeline.geometry.geodesy import lonlat_to_xyz, xyz_to_lonlat
from pipeline.geometry.rigid import kabsch
from pipeline.stages.bundle import initial_points


def truth_alignment(job_dir: Path, truth_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """The rigid transform (rotation, translation: body-fixed x' = R x + t, m) taking the
    job's DEM onto the truth (the module docstring)."""
    job = json.loads((Path(job_dir) / "job.json").read_text())
    ties = np.load(Path(job_dir) / "30-bundle" / "tiepoints.npz")
    cameras = [
        LinescanCamera(load_isd(truth_dir / f"{read_label(job[n]).product_id}_truth_isd.json"))
        for n in ("left", "right")
    ]
    return kabsch(ties["ground"], initial_points(cameras, [ties["left"], ties["right"]]))


def dem_errors(job_dir: Path, truth_dir: Path) -> dict[str, float]:
    """NMAD, RMSE and bias (m) of the job's DEM against the truth DEM after the rigid
    alignment, the number of cells compared, and the size of the alignment's shift (m);
    ``truth_dir`` holds ``truth_dem.tif`` and the ``<id>_truth_isd.json`` cameras."""
    job_dir, truth_dir = Path(job_dir), Path(truth_dir)
    ties = np.load(job_dir / "30-bundle" / "tiepoints.npz")
    rotation, translation = truth_alignment(job_dir, truth_dir)
    moved = dem_points(job_dir / "60-grid" / "dem.tif") @ rotation.T + translation
    truth = DemSurface.from_raster(truth_dir / "truth_dem.tif")
    difference = np.linalg.norm(moved, axis=1) - MOON_RADIUS_M - truth.height_at_xyz(moved)
    difference = difference[np.isfinite(difference)]
    median = np.median(difference)
    centre = ties["ground"].mean(axis=0)
    return {
        "lit_coverage": lit_coverage(moved, truth_dir, truth),
        "nmad_m": float(1.4826 * np.median(np.abs(difference - median))),
        "rmse_m": float(np.sqrt(np.mean(difference**2))),
        "bias_m": float(np.mean(difference)),
        "cells": int(difference.size),
        "alignment_shift_m": float(np.linalg.norm(rotation @ centre + translation - centre)),
    }


SHADOW_DN = 8
"""Truth ortho values at or below this are cast shadow (its shadows are ~1 % of sunlit)."""


def lit_coverage(points: np.ndarray, truth_dir: Path, truth: DemSurface) -> float:
    """Fraction of the sunlit truth cells inside the DEM's footprint (the convex hull of its
    aligned cells) that a DEM cell covers. The truth ortho has the left image's lighting."""
    with rasterio.open(truth_dir / "ortho.tif") as src:
        ortho = src.read(1)
        to_cell = ~src.transform
    lon, lat, _ = xyz_to_lonlat(points)
    x, y = Transformer.from_crs(MOON_LONLAT, truth.crs, always_xy=True).transform(lon, lat)
    col, row = to_cell @ (np.asarray(x), np.asarray(y))
    covered = np.zeros(ortho.shape, bool)
    inside = (row >= 0) & (col >= 0) & (row < ortho.shape[0]) & (col < ortho.shape[1])
    covered[row[inside].astype(int), col[inside].astype(int)] = True
    hull = np.zeros(ortho.shape, np.uint8)
    corners = np.column_stack([col[inside], row[inside]]).astype(np.float32)
    cv2.fillConvexPoly(hull, cv2.convexHull(corners).astype(np.int32), 1)
    lit = (hull > 0) & (ortho > SHADOW_DN)
    # DEM cells are coarser than truth cells: count a truth cell covered if a DEM cell lies
    # within one DEM posting of it.
    truth_cells_per_dem_cell = hull.sum() / max(len(points), 1)
    radius = max(1, int(np.ceil(np.sqrt(truth_cells_per_dem_cell))))
    grown = cv2.dilate(covered.astype(np.uint8), np.ones((2 * radius + 1,) * 2, np.uint8)) > 0
    return float((grown & lit).sum() / max(lit.sum(), 1))


def dem_points(path: Path) -> np.ndarray:
    """Body-fixed points (N, 3) m of a DEM's valid cell centres."""
    with rasterio.open(path) as src:
        dem = src.read(1, masked=True)
        rows, cols = np.nonzero(~np.ma.getmaskarray(dem))
        xs, ys = rasterio.transform.xy(src.transform, rows, cols)
        to_lonlat = Transformer.from_crs(CRS(src.crs), MOON_LONLAT, always_xy=True)
    lon, lat = to_lonlat.transform(np.asarray(xs), np.asarray(ys))
    return lonlat_to_xyz(lon, lat, dem.data[rows, cols].astype(float))
