"""The cameras the stages after bundle look through, and what they see: the bundle stage's
adjusted cameras (``adjusted_cameras``), and the stereo stage's disparities triangulated
through a pair of cameras (``triangulate_disparities``: the triangulate stage, and align's
re-pass through the moved cameras). Ground points are body-fixed metres; rays meet at the
midpoint of their closest approach (``pipeline.geometry.rays.midpoint``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pipeline.camera import Adjustment, LinescanCamera
from pipeline.formats.product import open_side
from pipeline.geometry.rays import midpoint
from pipeline.geometry.rectify import Rectification
from pipeline.stage import StageContext
from pipeline.stages.chips import crop_windows, read_chip

CHUNK = 1_000_000
"""Disparities triangulated at a time (between cancellation checks and progress reports)."""


def adjusted_cameras(bundle_dir: Path, spec: dict) -> list[LinescanCamera]:
    """The two cameras with the bundle stage's adjustments applied."""
    vectors = json.loads((bundle_dir / "adjustments.json").read_text())
    return [
        open_side(spec, name).camera.with_adjustment(Adjustment.from_vector(vectors[name]))
        for name in ("left", "right")
    ]


def triangulate_disparities(
    stereo: Path, crop: Path, cameras: list, context: StageContext
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground points (N, 3) body-fixed m of the stereo stage's valid disparities inside the
    left chip, seen through ``cameras`` (left, right: anything with ``look_vectors``), their
    triangulation errors (m, float32) and the left chip's brightness there (float32)."""
    disparity = read_chip(stereo / "disparity.tif")
    rect = Rectification.from_dict(json.loads((stereo / "rectification.json").read_text()))
    windows = crop_windows(crop)
    left_chip = read_chip(crop / "left.tif")
    v, u = np.nonzero(np.isfinite(disparity))
    d = disparity[v, u].astype(np.float64)
    xl, yl = rect.to_chip(rect.left, u.astype(float), v.astype(float))
    xr, yr = rect.to_chip(rect.right, u + d, v.astype(float))
    inside = (
        (xl >= -0.5)
        & (yl >= -0.5)
        & (xl < left_chip.shape[1] - 0.5)
        & (yl < left_chip.shape[0] - 0.5)
    )
    xl, yl, xr, yr = xl[inside], yl[inside], xr[inside], yr[inside]
    points = np.empty((len(xl), 3))
    errors = np.empty(len(xl))
    for start in range(0, len(xl), CHUNK):
        context.check_cancelled()
        part = slice(start, start + CHUNK)
        rays = []
        for camera, (x, y), name in zip(
            cameras, ((xl[part], yl[part]), (xr[part], yr[part])), ("left", "right")
        ):
            rays.append(camera.look_vectors(*windows[name].to_image(x, y)))
        points[part], errors[part] = midpoint(rays[0][0], rays[0][1], rays[1][0], rays[1][1])
        context.report(min(1.0, (start + CHUNK) / max(len(xl), 1)))
    intensity = left_chip[
        np.clip(np.rint(yl).astype(int), 0, left_chip.shape[0] - 1),
        np.clip(np.rint(xl).astype(int), 0, left_chip.shape[1] - 1),
    ]
    return points, errors.astype(np.float32), intensity.astype(np.float32)
