"""Stage grid: the tiles' point clouds onto one local stereographic grid
(docs/architecture.md, Conventions and Tiles).

Each cell takes the inverse-distance-weighted mean of the points within the search radius
of its centre, from whichever tile they come; cells with none are no-data
(``pipeline.stages.tiled_grid``). Outputs Cloud Optimised GeoTIFFs: the DEM (float32, metres
above the 1737.4 km sphere), the mean triangulation error, the point count, and an ortho
image of the left chip.
"""

from __future__ import annotations

from pipeline.formats.pds4 import read_label
from pipeline.parameters import Parameter
from pipeline.stage import StageContext
from pipeline.stages.tiled_grid import grid_tiles
from pipeline.stages.tiles import load_layout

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
    """The grid stage: the tiles' triangulated clouds onto the DEM grid (``grid_tiles``)."""
    points = context.inputs["triangulate"]
    posting = context.spec["posting_m"] or default_posting(context.spec)
    radius = context.spec["search_radius_m"] or 1.5 * posting
    return grid_tiles(context, points, load_layout(points), posting, radius)


def default_posting(spec: dict) -> float:
    """The coarser of the two images' GSDs (label pixel resolution), 0.25 m if unknown."""
    resolutions = [read_label(spec[name]).pixel_resolution_m for name in ("left", "right")]
    return max((r for r in resolutions if r), default=0.25)
