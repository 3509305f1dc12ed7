"""Heights under the maps' cursor readout (``server.review.heights``): a DEM's at a
lon/lat (review maps), the catalogued reference DTMs' (catalog map), and an image
position's ground point through its product's camera with the reference DTMs' height
there (pair page), and a lattice of an image's positions on the ground (the catalog map's
product imagery). Lon/lat in degrees on the 1737.4 km sphere, heights in metres above
it; height, source and source id null without a covering raster."""

from __future__ import annotations

import json
from dataclasses import asdict
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query

from pipeline.errors import OhrcError
from pipeline.formats.product import Product as ImageProduct
from server.api.deps import DemDep, SessionDep, SettingsDep, answers
from server.api.review_schemas import GroundGridOut, PixelIn, PointHeightOut, PointIn
from server.catalog.pair_geometry import open_product
from server.core.models import Product
from server.core.settings import Settings
from server.review.heights import dem_height, ground_grid, pixel_ground, reference_height
from server.review.rasters import dem_info

router = APIRouter(tags=["heights"])
MAX_GRID = 65
"""Points along each side of an image's ground lattice at most."""


@router.get("/dems/{dem_id}/height", response_model=PointHeightOut, summary="A DEM's height")
def dem_point(
    dem: DemDep, point: Annotated[PointIn, Query()], settings: SettingsDep
) -> PointHeightOut:
    """The DEM's height at the point, bilinear between its cells in its own map CRS; 404
    for an unknown DEM, 422 for a point off the sphere's ranges or a DEM whose CRS is not
    lunar."""
    with answers():
        dem_info(dem.path)  # refuses a raster whose CRS is not lunar and metric
        found = dem_height(
            dem.path, point.lon, point.lat, settings.allowed_roots, dem.label, dem.id
        )
    return PointHeightOut(**asdict(found))


@router.get("/reference-dtms/height", response_model=PointHeightOut, summary="The NAC DTMs' height")
def reference_point(
    point: Annotated[PointIn, Query()], session: SessionDep, settings: SettingsDep
) -> PointHeightOut:
    """The height at the point of the finest catalogued reference DTM holding a value
    there, named by its file and its DEM id (``dtm:<id>``)."""
    return PointHeightOut(
        **asdict(reference_height(session, point.lon, point.lat, settings.allowed_roots))
    )


@router.get(
    "/products/{product_id}/ground",
    response_model=PointHeightOut,
    summary="An image position on the ground",
)
def pixel_point(
    product_id: str,
    pixel: Annotated[PixelIn, Query()],
    session: SessionDep,
    settings: SettingsDep,
) -> PointHeightOut:
    """Where the ray of the image position meets the catalogued reference DTMs through
    the product's camera (on the 1737.4 km sphere where none covers it); 404 for an
    unknown product, 422 for a position outside its image, 409 without its camera."""
    row = session.get(Product, product_id)
    if row is None:
        raise HTTPException(404, f"no product {product_id!r} in the catalog")
    if pixel.x > row.samples or pixel.y > row.lines:
        raise HTTPException(
            422,
            f"pixel ({pixel.x:g}, {pixel.y:g}) lies outside the image of "
            f"{row.samples} x {row.lines} pixels",
        )
    product = _product_with_camera(row, settings)
    roots = settings.allowed_roots
    with answers():
        found = pixel_ground(
            product,
            pixel.x,
            pixel.y,
            lambda lon, lat: reference_height(session, lon, lat, roots),
        )
    return PointHeightOut(**asdict(found))


@router.get(
    "/products/{product_id}/ground-grid",
    response_model=GroundGridOut,
    summary="The image's lattice on the ground",
)
def image_grid(
    product_id: str,
    session: SessionDep,
    settings: SettingsDep,
    size: Annotated[int, Query(ge=2, le=MAX_GRID, description="points along each side")] = 9,
) -> GroundGridOut:
    """A ``size`` x ``size`` lattice of the image's positions taken to the ground through
    the product's camera, at the reference DTMs' height under the image centre (the map's
    product imagery drapes the image on it); 404 for an unknown product, 409 without its
    camera."""
    row = session.get(Product, product_id)
    if row is None:
        raise HTTPException(404, f"no product {product_id!r} in the catalog")
    product = _product_with_camera(row, settings)
    roots = settings.allowed_roots
    with answers():
        grid = ground_grid(
            product,
            size,
            lambda lon, lat: reference_height(session, lon, lat, roots),
            json.loads(row.footprint_geojson)["coordinates"][0] if row.footprint_geojson else None,
        )
    return GroundGridOut(**asdict(grid))


def _product_with_camera(row: Product, settings: Settings) -> ImageProduct:
    """The product's image and camera; 409 saying what is missing."""
    try:
        return open_product(row, settings.allowed_roots)
    except OhrcError as exc:
        raise HTTPException(409, str(exc)) from None
