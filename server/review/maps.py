"""Rendered DEM map tiles (PNG) and legends: a DEM or its reference on the DEM's tile
matrix (``server.review.tiles``), drawn in a style (``server.review.styles``).

``layer=reference`` draws the reference raster sampled (``server.review.warp``) at exactly the
tile pixels of the DEM's layer, so two maps side by side share one projection and view.
The difference style is DEM - reference on the same pixels. Tiles are cached in memory per
file version of both rasters and the drawing parameters.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from server.catalog.tiling import encode_png as tiling_png
from server.review.rasters import FileVersion, ReviewError, dem_info, grid_of
from server.review.styles import Style, draw, legend
from server.review.tiles import TileMatrix, read_tile_heights
from server.review.warp import difference_limit, warp_onto

MARGIN = 1
"""Tile pixels read around a tile so that gradients at its edges match its neighbours'."""
LAYERS = ("dem", "reference")


@dataclass(frozen=True)
class TileRequest:
    """One tile: the DEM's and the reference's file versions (reference None when there
    is none), zoom and indices, the drawing style and the layer (dem or reference)."""

    dem: FileVersion
    reference: FileVersion | None
    z: int
    x: int
    y: int
    style: Style
    layer: str = "dem"

    @property
    def etag(self) -> str:
        """An HTTP entity tag that changes with any input of the tile."""
        return f'"{hashlib.sha1(repr(self).encode()).hexdigest()[:20]}"'

    @property
    def reference_path(self) -> str:
        """The reference's file (``tile_request`` refuses a layer or style needing a missing
        reference; ReviewError for a request built without that check)."""
        if self.reference is None:
            raise ReviewError("this tile has no reference DTM")
        return self.reference.path


def tile_request(
    dem: Path, reference: Path | None, z: int, x: int, y: int, style: Style, layer: str
) -> TileRequest:
    """A checked tile request with the style's limits filled in: TileRangeError for a tile
    outside the matrix, ReviewError when the layer or style needs a missing reference."""
    TileMatrix(grid_of(dem)).check(z, x, y)
    style = scale_limits(dem, reference, style, layer)
    return TileRequest(
        FileVersion.of(dem), FileVersion.of(reference) if reference else None, z, x, y, style, layer
    )


def scale_limits(dem: Path, reference: Path | None, style: Style, layer: str = "dem") -> Style:
    """The style with its colour limits: the DEM's height range for colour relief (also on
    the reference layer, so both maps share colours), +/- the DEM's difference limit."""
    if layer not in LAYERS:
        raise ReviewError(f"layer must be one of {', '.join(LAYERS)}, got {layer!r}")
    needs_reference = layer == "reference" or style.name == "difference"
    if needs_reference and reference is None:
        raise ReviewError(
            "this DEM has no reference DTM: pass reference=dtm:<id> (list them "
            "with GET /api/reference-dtms)"
        )
    if style.name == "difference" and reference is not None:
        if layer == "reference":
            raise ReviewError("the difference style is drawn on layer=dem only")
        dem_info(reference)  # refuses a reference without a lunar metric CRS
        limit = difference_limit(dem, reference)
        return replace(style, low=-limit, high=limit)
    if style.name == "color-relief":
        info = dem_info(dem)
        return replace(style, low=info.height_min_m, high=info.height_max_m)
    return style


def render_tile(request: TileRequest) -> bytes:
    """The PNG of a tile (cached)."""
    return _render(request)


@lru_cache(maxsize=512)
def _render(request: TileRequest) -> bytes:
    matrix = TileMatrix(grid_of(request.dem.path))
    z, x, y = request.z, request.x, request.y
    if request.layer == "reference":
        heights = warp_onto(request.reference_path, matrix.tile_grid(z, x, y, MARGIN))
    else:
        heights = read_tile_heights(request.dem.path, matrix, z, x, y, MARGIN)
    if request.style.name == "difference":
        heights = heights - warp_onto(request.reference_path, matrix.tile_grid(z, x, y, MARGIN))
    posting = matrix.grid.posting_m * matrix.factor(z)
    return encode_png(draw(request.style, heights, posting, MARGIN))


def encode_png(rgba: np.ndarray) -> bytes:
    """PNG bytes of an RGBA uint8 image (server.catalog.tiling's encoder, which takes BGRA)."""
    return tiling_png(rgba[..., [2, 1, 0, 3]])


def style_legend(dem: Path, reference: Path | None, style: Style) -> dict:
    """The legend of a style for this DEM: colour stops, limits and units."""
    return legend(scale_limits(dem, reference, style))
