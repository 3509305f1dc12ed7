"""Catalogued OHRC products: filtered, paginated listing and single products."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query
from sqlalchemy import Select, func, select
from sqlalchemy.orm import selectinload

from server.api.deps import SessionDep, parse_bbox
from server.api.schemas import ProductOut, ProductPage
from server.core.models import Product, bbox_overlaps

router = APIRouter(prefix="/products", tags=["products"])


def _utc(value: datetime) -> datetime:
    """A query time as aware UTC (a time without zone is read as UTC)."""
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value


def _filtered(
    bbox: str | None,
    start: datetime | None,
    end: datetime | None,
    processing_level: str | None,
    sun_elevation_min: float | None,
    sun_elevation_max: float | None,
) -> Select[Product]:
    """Products matching every given filter (times: the acquisition overlaps start..end)."""
    query = select(Product)
    if bbox is not None:
        query = query.where(bbox_overlaps(Product, parse_bbox(bbox)))
    if start is not None:
        query = query.where(Product.stop_utc >= _utc(start))
    if end is not None:
        query = query.where(Product.start_utc <= _utc(end))
    if processing_level is not None:
        query = query.where(Product.processing_level == processing_level)
    if sun_elevation_min is not None:
        query = query.where(Product.sun_elevation_deg >= sun_elevation_min)
    if sun_elevation_max is not None:
        query = query.where(Product.sun_elevation_deg <= sun_elevation_max)
    return query


@router.get("", response_model=ProductPage)
def list_products(
    session: SessionDep,
    bbox: Annotated[
        str | None,
        Query(
            description="lon_min,lat_min,lon_max,lat_max, degrees, longitudes 0..360 east; "
            "lon_min > lon_max selects across the 0/360 seam"
        ),
    ] = None,
    start: Annotated[datetime | None, Query(description="acquired at or after (UTC)")] = None,
    end: Annotated[datetime | None, Query(description="acquired at or before (UTC)")] = None,
    processing_level: Literal["raw", "calibrated"] | None = None,
    sun_elevation_min: Annotated[float | None, Query(ge=-90, le=90)] = None,
    sun_elevation_max: Annotated[float | None, Query(ge=-90, le=90)] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> ProductPage:
    """Products matching the filters, by acquisition time, with the total number of matches."""
    query = _filtered(bbox, start, end, processing_level, sun_elevation_min, sun_elevation_max)
    total = session.scalar(select(func.count()).select_from(query.subquery()))
    rows = session.scalars(
        query.options(selectinload(Product.camera))
        .order_by(Product.start_utc, Product.id)
        .limit(limit)
        .offset(offset)
    )
    items = [ProductOut.model_validate(row) for row in rows]
    return ProductPage(total=total or 0, limit=limit, offset=offset, items=items)


@router.get("/{product_id}", response_model=ProductOut)
def get_product(product_id: str, session: SessionDep) -> ProductOut:
    """One product by id; 404 when the catalog does not hold it."""
    row = session.get(Product, product_id)
    if row is None:
        raise HTTPException(
            404,
            f"no product {product_id!r} in the catalog: list ids with GET /api/products "
            "or ingest its folder with POST /api/ingest",
        )
    return ProductOut.model_validate(row)
