"""Stage triangulate: every valid disparity to a ground point, by the midpoint of the two
adjusted cameras' rays, with the triangulation error (the rays' closest distance)."""

from __future__ import annotations

import numpy as np

from pipeline.stage import StageContext
from pipeline.stages.cameras import adjusted_cameras, triangulate_disparities


def run(context: StageContext) -> dict:
    cameras = adjusted_cameras(context.inputs["bundle"], context.spec)
    points, errors, intensity = triangulate_disparities(
        context.inputs["stereo"], context.inputs["crop"], cameras, context
    )
    np.savez(context.out / "points.npz", xyz=points, error=errors, intensity=intensity)
    return {
        "points": int(len(points)),
        "triangulation_error_mean_m": float(np.mean(errors)) if len(errors) else None,
        "triangulation_error_median_m": float(np.median(errors)) if len(errors) else None,
        "triangulation_error_std_m": float(np.std(errors)) if len(errors) else None,
    }
