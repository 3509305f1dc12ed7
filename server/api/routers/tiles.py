"""Image tiles of a product for the zoomable viewers: the pyramid's description and PNG
tiles with a contrast stretch (``server.catalog.browse``, ``server.catalog.tiling``). A
product catalogued before pyramids existed gets its pyramid at its first request here."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request, Response

from pipeline.errors import ImageError
from server.api.deps import SessionDep, SettingsDep
from server.api.http_cache import TILE_CACHE, cached
from server.api.schemas import StretchOut, TileInfoOut
from server.catalog.browse import (
    TILE_SIZE,
    Pyramid,
    browse_folder,
    current_pyramid,
    ensure_pyramid,
)
from server.catalog.tiling import TileRangeError, read_tile, resolutions, tile_area, tile_png
from server.core.admission import rendering
from server.core.models import Product
from server.core.paths import PathRefused, resolve_inside
from server.core.settings import Settings

router = APIRouter(prefix="/products/{product_id}/tiles", tags=["tiles"])
Dn = Annotated[float | None, Query(ge=0, le=255, description="stretch bound, DN")]


def product_pyramid(
    request: Request, session: SessionDep, settings: Settings, product_id: str
) -> Pyramid:
    """The product's pyramid, built now (holding a rendering slot) if it is missing or
    stale; 404 for an unknown product, 409 when it has no 8-bit image or its label cannot
    be read."""
    row = session.get(Product, product_id)
    if row is None:
        raise HTTPException(
            404, f"no product {product_id!r} in the catalog: list ids with GET /api/products"
        )
    folder = browse_folder(settings.data_dir)
    try:
        pyramid = current_pyramid(row, folder)
        if pyramid is not None:
            return pyramid
        label_path = resolve_inside(row.label_path, settings.allowed_roots, "label")
        with rendering(request):
            return ensure_pyramid(row, folder, label_path)
    except (ImageError, PathRefused) as exc:
        raise HTTPException(409, str(exc)) from None


@router.get("", response_model=TileInfoOut)
def tile_info(
    product_id: str, request: Request, session: SessionDep, settings: SettingsDep
) -> TileInfoOut:
    """How to address the product's tiles: image size, zoom levels and their resolutions,
    the tile URL template and the default stretch (2nd and 98th percentile DN)."""
    pyramid = product_pyramid(request, session, settings, product_id)
    return TileInfoOut(
        width=pyramid.width,
        height=pyramid.height,
        tile_size=TILE_SIZE,
        max_zoom=pyramid.max_zoom,
        resolutions=resolutions(pyramid.max_zoom),
        url=f"/api/products/{product_id}/tiles/{{z}}/{{x}}/{{y}}.png",
        stretch=StretchOut(low=pyramid.low, high=pyramid.high),
    )


@router.get(
    "/{z}/{x}/{y}.png", response_class=Response, responses={200: {"content": {"image/png": {}}}}
)
def tile(
    product_id: str,
    z: int,
    x: int,
    y: int,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    low: Dn = None,
    high: Dn = None,
) -> Response:
    """A 256 x 256 PNG tile, stretched linearly from ``low`` (black) to ``high`` (white)
    DN (default: the stored percentiles); greyscale, or RGBA with transparent pixels past
    the image's edge. 404 for a tile outside the image, 422 unless low < high."""
    pyramid = product_pyramid(request, session, settings, product_id)
    low = pyramid.low if low is None else low
    high = pyramid.high if high is None else high
    if not low < high:
        raise HTTPException(422, f"low ({low:g}) must be less than high ({high:g}) DN")
    try:
        area = tile_area(pyramid, z, x, y)
    except TileRangeError as exc:
        raise HTTPException(404, f"product {product_id}: {exc}") from None
    etag = f'"{pyramid.key}-{z}-{x}-{y}-{low!r}-{high!r}"'

    def render() -> bytes:
        try:
            return tile_png(read_tile(pyramid, area), low, high)
        except PathRefused as exc:  # the pyramid file now leads outside the data directory
            raise HTTPException(409, str(exc)) from None

    return cached(request, etag, TILE_CACHE, "image/png", render, keep=True)
