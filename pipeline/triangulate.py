"""Stage triangulate: every valid disparity to a ground point, by the midpoint of the two
adjusted cameras' rays, with the triangulation error (the rays' closest distance)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pipeline.bundle import adjusted_cameras
from pipeline.crop import crop_windows, read_chip
from pipeline.rectify import Rectification
from pipeline.stage import StageContext
from pipeline.triangulation import midpoint

CHUNK = 1_000_000


def run(context: StageContext) -> dict:
    cameras = adjusted_cameras(context.inputs["bundle"], context.spec)
    points, errors, intensity = triangulate_disparities(context.inputs["stereo"],
                                                        context.inputs["crop"], cameras, context)
    np.savez(context.out / "points.npz", xyz=points, error=errors, intensity=intensity)
    return {"points": int(len(points)),
            "triangulation_error_mean_m": float(np.mean(errors)) if len(errors) else None,
            "triangulation_error_median_m": float(np.median(errors)) if len(errors) else None,
            "triangulation_error_std_m": float(np.std(errors)) if len(errors) else None}


def triangulate_disparities(stereo: Path, crop: Path, cameras: list, context: StageContext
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
    inside = ((xl >= -0.5) & (yl >= -0.5) & (xl < left_chip.shape[1] - 0.5)
              & (yl < left_chip.shape[0] - 0.5))
    xl, yl, xr, yr = xl[inside], yl[inside], xr[inside], yr[inside]
    points = np.empty((len(xl), 3))
    errors = np.empty(len(xl))
    for start in range(0, len(xl), CHUNK):
        context.check_cancelled()
        part = slice(start, start + CHUNK)
        rays = []
        for camera, (x, y), name in zip(cameras, ((xl[part], yl[part]), (xr[part], yr[part])),
                                        ("left", "right")):
            rays.append(camera.look_vectors(*windows[name].to_image(x, y)))
        points[part], errors[part] = midpoint(rays[0][0], rays[0][1], rays[1][0], rays[1][1])
        context.report(min(1.0, (start + CHUNK) / max(len(xl), 1)))
    intensity = left_chip[np.clip(np.rint(yl).astype(int), 0, left_chip.shape[0] - 1),
                          np.clip(np.rint(xl).astype(int), 0, left_chip.shape[1] - 1)]
    return points, errors.astype(np.float32), intensity.astype(np.float32)
