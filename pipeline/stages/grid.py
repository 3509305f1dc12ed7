"""Stage grid: the point cloud onto a local stereographic grid (docs/architecture.md,
Conventions).

Each cell takes the inverse-distance-weighted mean of the points within the search radius
of its centre; cells with none are no-data (``pipeline.geometry.gridding.grid_points``).
Outputs Cloud Optimised GeoTIFFs: the DEM (float32, metres above the 1737.4 km sphere), the
mean triangulation error, the point count, and an ortho image of the left chip.
"""

from __future__ import annotations

import numpy as np

from pipeline.formats.pds4 import read_label
from pipeline.geometry.gridding import grid_points
from pipeline.parameters import Parameter
from pipeline.stage import StageContext

PARAMETERS = (
    Parameter(
        "posting_m",
        "number",
        None,
        "DEM posting (cell size)",
        unit="m",
        minimum=0.01,
        maximum=100,
        advanced=False,
        derived="the coarser GSD of the two images",
    ),
    Parameter(
        "search_radius_m",
        "number",
        None,
        "points within this distance of a cell's centre make its height",
        unit="m",
        above=0,
        maximum=1000,
        derived="1.5 x the posting",
    ),
)


def run(context: StageContext) -> dict:
    """The grid stage: the triangulated cloud onto the DEM grid (``grid_points``)."""
    cloud = np.load(context.inputs["triangulate"] / "points.npz")
    posting = context.spec["posting_m"] or default_posting(context.spec)
    radius = context.spec["search_radius_m"] or 1.5 * posting
    return grid_points(
        cloud["xyz"], cloud["error"], cloud["intensity"], posting, radius, context.out
    )


def default_posting(spec: dict) -> float:
    """The coarser of the two images' GSDs (label pixel resolution), 0.25 m if unknown."""
    resolutions = [read_label(spec[name]).pixel_resolution_m for name in ("left", "right")]
    return max((r for r in resolutions if r), default=0.25)
