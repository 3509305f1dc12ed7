"""Every product footprint as one GeoJSON FeatureCollection, for the catalog map, and the
map's user basemap (``OHRC_BASEMAP``, ``server.catalog.basemap``) with its tiles.

Built from one Core query (no ORM objects) and written out as text: the stored footprint
Polygon is embedded as it is (``ProductOut.footprint``: lon 0..360 east continuous across
the seam, lat degrees); a product without a footprint is a feature with a null geometry.
On SQLite the database writes each feature's text itself (its JSON functions), three times
faster than formatting the rows in Python, which other databases do.

The ETag is the catalog's version, (products, latest update): adding, changing or removing
a product changes it. A client revalidates with If-None-Match and gets 304 while it holds;
the application keeps the body of the latest version, so other clients get it without a
rebuild.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import Any

from fastapi import APIRouter, HTTPException, Request, Response
from pydantic import BaseModel, Field
from sqlalchemy import Row, SQLColumnExpression, Text, func, literal, select, type_coerce
from sqlalchemy.orm import Session
from sqlalchemy.sql.elements import ColumnElement

from server.api.deps import SessionDep, SettingsDep
from server.api.http_cache import TILE_CACHE, cached
from server.catalog.basemap import (
    MAX_ZOOM,
    TILE_SIZE,
    Basemap,
    BasemapError,
    BasemapKind,
    parse_basemap,
    tile_bounds,
)
from server.catalog.basemap import render_tile as render_basemap_tile
from server.core.models import Product
from server.core.settings import Settings

router = APIRouter(prefix="/footprints", tags=["products"])
PROPERTIES = (
    Product.id,
    Product.processing_level,
    Product.start_utc,
    Product.sun_elevation_deg,
    Product.sun_azimuth_deg,
    Product.pixel_resolution_m,
    Product.orbit_number,
)
"""The feature properties, under the column names."""
ORDER = (Product.start_utc, Product.id)


@router.get("", response_class=Response, responses={200: {"content": {"application/geo+json": {}}}})
def footprints(request: Request, session: SessionDep) -> Response:
    """A FeatureCollection of every product's footprint, by acquisition time; properties
    id, processing_level, start_utc (ISO 8601 UTC), sun_elevation_deg, sun_azimuth_deg,
    pixel_resolution_m, orbit_number. Answers 304 to an If-None-Match holding its ETag."""
    count, latest = session.execute(select(func.count(), func.max(Product.updated_at))).one()
    etag = f'"{count}-{latest.timestamp() if latest else 0}"'
    state = request.app.state

    def body() -> bytes:
        kept = getattr(state, "footprints_body", None)
        if kept is None or kept[0] != etag:
            kept = state.footprints_body = (etag, feature_collection(session))
        return kept[1]

    return cached(request, etag, "no-cache", "application/geo+json", body)


def feature_collection(session: Session, in_database: bool | None = None) -> bytes:
    """The FeatureCollection's JSON text; ``in_database`` (default: on SQLite) has the
    database write the features."""
    connection = session.connection()
    if in_database is None:
        in_database = connection.dialect.name == "sqlite"
    if in_database:
        texts: Iterable[str] = connection.execute(
            select(_sqlite_feature()).order_by(*ORDER)
        ).scalars()
    else:
        texts = map(
            _feature,
            connection.execute(select(Product.footprint_geojson, *PROPERTIES).order_by(*ORDER)),
        )
    return ('{"type":"FeatureCollection","features":[' + ",".join(texts) + "]}").encode()


def _feature(row: Row) -> str:
    """One feature's text from its row (geometry text, then the properties)."""
    geometry, *values = row
    properties = dict(zip((column.key for column in PROPERTIES), values))
    properties["start_utc"] = properties["start_utc"].isoformat().replace("+00:00", "Z")
    return (
        f'{{"type":"Feature","id":{json.dumps(properties["id"])},'
        f'"geometry":{geometry or "null"},"properties":{json.dumps(properties)}}}'
    )


def _sqlite_feature() -> ColumnElement[str]:
    """SQLite's expression of ``_feature``: times from their stored text, which SQLAlchemy
    writes as YYYY-MM-DD HH:MM:SS.ffffff (UTC here), as ISO 8601 with Z and no zero
    fraction, the form of the API's other times."""
    values: dict[str, SQLColumnExpression[Any]] = {column.key: column for column in PROPERTIES}
    stored = type_coerce(Product.start_utc, Text)
    values["start_utc"] = func.replace(func.replace(stored, " ", "T"), ".000000", "") + "Z"
    properties = func.json_object(
        *(part for name, value in values.items() for part in (name, value))
    )
    return (
        literal('{"type":"Feature","id":', Text)
        + func.json_quote(Product.id)
        + ',"geometry":'
        + func.coalesce(Product.footprint_geojson, "null")
        + ',"properties":'
        + properties
        + "}"
    )


class BasemapOut(BaseModel):
    """The catalog map's user basemap (``OHRC_BASEMAP``): its name, whether the app renders
    it from a GeoTIFF or the browser fetches an XYZ or WMTS URL, and its tile URL template
    (grid: ``server.catalog.basemap``: 2 x 1 tiles at zoom 0, columns from ``lon_origin``)."""

    name: str
    kind: BasemapKind
    url: str = Field(
        description="tile URL template with {z}, {x} and {y}, or for WMTS {TileMatrix}, "
        "{TileRow} and {TileCol}"
    )
    max_zoom: int
    tile_size: int
    lon_origin: float = Field(description="longitude (deg east) of the tile columns' left edge")


NO_BASEMAP = "no basemap: set OHRC_BASEMAP to a GeoTIFF path or an XYZ or WMTS tile URL template"


def _basemap(settings: Settings) -> Basemap:
    """The configured basemap; 404 when none is set, 409 when the setting is unusable."""
    if settings.basemap is None:
        raise HTTPException(404, NO_BASEMAP)
    try:
        return parse_basemap(settings.basemap)
    except BasemapError as exc:
        raise HTTPException(409, str(exc)) from None


@router.get("/basemaps", response_model=list[BasemapOut])
def basemaps(settings: SettingsDep) -> list[BasemapOut]:
    """The user basemaps and where their tiles are: the one OHRC_BASEMAP names, or none;
    409 when the setting is unusable."""
    if settings.basemap is None:
        return []
    chosen = _basemap(settings)
    url = chosen.url or "/api/footprints/basemap/{z}/{x}/{y}.png"
    return [
        BasemapOut(
            name=chosen.name,
            kind=chosen.kind,
            url=url,
            max_zoom=MAX_ZOOM,
            tile_size=TILE_SIZE,
            lon_origin=chosen.lon_origin,
        )
    ]


@router.get(
    "/basemap/{z}/{x}/{y}.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
def basemap_tile(z: int, x: int, y: int, request: Request, settings: SettingsDep) -> Response:
    """A PNG tile of the GeoTIFF basemap (RGBA, transparent outside its data); 404 for a tile
    outside the grid or an XYZ basemap (the browser fetches those itself), 409 for a file
    GDAL cannot read or reproject."""
    chosen = _basemap(settings)
    if chosen.path is None:
        raise HTTPException(
            404, f"basemap {chosen.name} is an {chosen.kind.upper()} URL: fetch its tiles there"
        )
    try:
        version = chosen.path.stat().st_mtime_ns
    except OSError as exc:
        raise HTTPException(409, f"basemap {chosen.path}: {exc}") from None
    try:
        tile_bounds(z, x, y)
    except BasemapError as exc:
        raise HTTPException(404, f"basemap {chosen.name}: {exc}") from None
    path = chosen.path

    def body() -> bytes:
        try:
            return render_basemap_tile(path, z, x, y)
        except BasemapError as exc:
            raise HTTPException(409, str(exc)) from None

    etag = f'"basemap-{version}-{z}-{x}-{y}"'
    return cached(request, etag, TILE_CACHE, "image/png", body, keep=True)
