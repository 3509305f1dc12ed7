"""Stage triangulate: every valid disparity to a ground point, by the midpoint of the two
adjusted cameras' rays, with the triangulation error (the rays' closest distance); tile by
tile, each tile's points in ``tiles/<id>/points.npz`` (docs/architecture.md, Tiles)."""

from __future__ import annotations

import numpy as np

from pipeline.stage import StageContext
from pipeline.stages.cameras import triangulate_tile
from pipeline.stages.tiles import load_layout, map_tiles, save_layout


def run(context: StageContext) -> dict:
    inputs = context.inputs
    tiles = load_layout(inputs["stereo"])
    save_layout(tiles, context.out)
    per_tile = map_tiles(
        context,
        tiles,
        triangulate_tile,
        inputs["stereo"],
        inputs["crop"],
        inputs["bundle"],
        context.spec,
    )
    points = sum(f["points"] for f in per_tile.values())
    sample = [e for f in per_tile.values() for e in f["error_sample_m"]]
    return {
        "points": points,
        "triangulation_error_mean_m": (
            sum(f["error_sum_m"] for f in per_tile.values()) / points if points else None
        ),
        "triangulation_error_median_m": float(np.median(sample)) if sample else None,
        "tiles": len(tiles),
    }
