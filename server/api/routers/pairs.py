"""Stereo pair candidates: filtered, sorted, paginated listing; one pair with the
explanation of its score; the criteria in force; a full rebuild; the pair page's image
geometry (the right window proposed for a left one, the common footprint on both images)."""

from __future__ import annotations

from dataclasses import asdict
from typing import TYPE_CHECKING, Annotated, Literal

from fastapi import APIRouter, HTTPException, Query
from pydantic import BaseModel, ConfigDict, Field, create_model, field_validator
from sqlalchemy import Row, select
from sqlalchemy.orm import Session

from pipeline.errors import OhrcError
from pipeline.pairs import PairCriteria, PairScore, explain
from server.api.deps import (
    SessionDep,
    SettingsDep,
    pair_or_404,
    pair_product,
    parse_bbox,
    unknown_pair,
)
from server.api.schemas import (
    OverlapOut,
    PairCountsOut,
    PairCriteriaIn,
    PairCriteriaOut,
    PairDetailOut,
    PairOut,
    PairPage,
    ProposeWindowIn,
    ProposeWindowOut,
)
from server.catalog.checks import checked_window
from server.catalog.memo import VersionMemo, version_key
from server.catalog.pair_geometry import (
    matched_shift,
    open_product,
    overlap_outline,
    propose,
    ring_window,
)
from server.catalog.pair_listing import NUMERIC_COLUMNS, SORT_COLUMNS, page_of_pairs, site_box
from server.catalog.pairs import (
    common_footprint_geojson,
    count_pairs,
    load_criteria,
    rebuild_pairs,
    save_criteria,
)
from server.core.models import Pair, Product

router = APIRouter(prefix="/pairs", tags=["pairs"])
VERDICTS: VersionMemo[PairScore] = VersionMemo()
FOOTPRINTS: VersionMemo[dict | None] = VersionMemo()

if TYPE_CHECKING:  # one of the sort columns, '-' first for descending
    SortKey = str
else:
    SortKey = Literal[tuple(k for name in SORT_COLUMNS for k in (name, f"-{name}"))]


class _PairQueryBase(BaseModel):
    """Query parameters of GET /api/pairs besides the range filters."""

    model_config = ConfigDict(extra="forbid")

    status: Literal["candidate", "rejected", "all"] = Field(
        "candidate", description="candidates (pass every hard criterion), rejected pairs, or all"
    )
    recommended: bool | None = None
    geometry_source: Literal["isd", "label"] | None = None
    product: str | None = Field(None, description="pairs with this product id")
    bbox: str | None = Field(
        None,
        description="lon_min,lat_min,lon_max,lat_max (0..360 east; "
        "lon_min > lon_max across 0/360): the common footprint's box "
        "overlaps it",
    )
    site: str | None = Field(
        None,
        description="lon,lat in degrees (0..360 east, or -180..180): pairs whose common "
        "footprint's box contains this point, as `ohrc pairs --site`",
    )
    sort: SortKey = Field("-score", description="a column, '-' first for descending")
    limit: int = Field(50, ge=1, le=1000)
    offset: int = Field(0, ge=0)

    @field_validator("site")
    @classmethod
    def _known_site(cls, site: str | None) -> str | None:
        if site is not None:
            site_box(site)  # ValueError: a 422 naming the field
        return site


if TYPE_CHECKING:  # with the range filters below (read by name)
    PairQuery = _PairQueryBase
else:
    PairQuery = create_model(
        "PairQuery",
        __base__=_PairQueryBase,
        **{
            f"{name}_{end}": (
                float | None,
                Field(None, description=f"{name} {word}", allow_inf_nan=False),
            )
            for name in NUMERIC_COLUMNS
            for end, word in (("min", "at least"), ("max", "at most"))
        },
    )


@router.get("", response_model=PairPage)
def list_pairs(session: SessionDep, query: Annotated[PairQuery, Query()]) -> PairPage:
    """Pairs matching the filters, sorted, with the total number of matches and each
    pair's risk flags and rejections under the criteria in force; 404 for an unknown
    product id."""
    if query.product is not None and session.get(Product, query.product) is None:
        raise HTTPException(
            404, f"no product {query.product!r} in the catalog: list ids with GET /api/products"
        )
    box = parse_bbox(query.bbox) if query.bbox is not None else None
    version = version_key(session)  # before the rows: what is kept is at least this new
    total, rows = page_of_pairs(session, query, box)
    items = []
    for row in rows:
        verdict = _verdict(session, version, row)
        items.append(
            PairOut.model_validate(
                row._asdict() | {"flags": verdict.flags, "rejections": verdict.rejections}
            )
        )
    return PairPage(total=total, limit=query.limit, offset=query.offset, items=items)


def _verdict(session: Session, version: tuple[str, int], row: Row) -> PairScore:
    """The score terms, risk flags and failed hard criteria of a pair row under the
    criteria in force, computed once per pair table version."""
    return VERDICTS.get(version, row.id, lambda: explain(row, load_criteria(session)))


@router.get("/criteria", response_model=PairCriteriaOut)
def get_criteria(session: SessionDep) -> PairCriteriaOut:
    """The criteria in force (defaults until changed) and the pair counts under them."""
    return _criteria_out(session, load_criteria(session))


@router.put("/criteria", response_model=PairCriteriaOut)
def put_criteria(changes: PairCriteriaIn, session: SessionDep) -> PairCriteriaOut:
    """Change some criteria and rescore every pair (the geometry is kept)."""
    given = changes.model_dump(exclude_none=True)
    try:
        criteria = PairCriteria.from_dict(load_criteria(session).as_dict() | given)
    except OhrcError as exc:
        raise HTTPException(422, str(exc)) from None
    save_criteria(session, criteria)
    return _criteria_out(session, criteria)


@router.post("/rebuild", response_model=PairCountsOut)
def rebuild(session: SessionDep) -> PairCountsOut:
    """Recompute every pair's geometry from the catalogued products."""
    rebuild_pairs(session)
    return PairCountsOut.model_validate(count_pairs(session))


def _criteria_out(session: Session, criteria: PairCriteria) -> PairCriteriaOut:
    counts = PairCountsOut.model_validate(count_pairs(session))
    return PairCriteriaOut(criteria=criteria.as_dict(), counts=counts)


@router.get("/{pair_id}", response_model=PairDetailOut)
def get_pair(pair_id: int, session: SessionDep) -> PairDetailOut:
    """One pair with its score terms, flags, rejections and common footprint; 404 if
    unknown."""
    table = Pair.__table__
    version = version_key(session)
    row = session.execute(select(table).where(table.c.id == pair_id)).first()
    if row is None:
        raise unknown_pair(pair_id)
    verdict = _verdict(session, version, row)
    return PairDetailOut.model_validate(
        row._asdict()
        | {
            "flags": verdict.flags,
            "rejections": verdict.rejections,
            "terms": [asdict(term) for term in verdict.terms],
            "common_footprint": FOOTPRINTS.get(
                version, row.id, lambda: common_footprint_geojson(session, row)
            ),
        }
    )


@router.post("/{pair_id}/propose-window", response_model=ProposeWindowOut)
def propose_window(
    pair_id: int, body: ProposeWindowIn, session: SessionDep, settings: SettingsDep
) -> ProposeWindowOut:
    """The right window seeing a window drawn on the left image: projected through the
    cameras, then moved by a coarse match. 422 for a window outside the left image, 409
    when an image or camera is missing."""
    pair = pair_or_404(session, pair_id)
    left, right = pair_product(session, pair.left_id), pair_product(session, pair.right_id)
    try:
        window = checked_window(body.left_window, left, "left_window")
    except OhrcError as exc:
        raise HTTPException(422, str(exc)) from None
    try:
        proposal = propose(left, right, window, settings.allowed_roots)
    except OhrcError as exc:
        raise HTTPException(409, str(exc)) from None
    return ProposeWindowOut(**asdict(proposal))


@router.get("/{pair_id}/overlap", response_model=OverlapOut)
def overlap(pair_id: int, session: SessionDep, settings: SettingsDep) -> OverlapOut:
    """The common footprint as closed rings [[x, y], ...] (sample, line) on each image,
    through the cameras, moved by the coarse match of the left image's centre (empty when
    their footprints do not meet), and the left window covering it (the pair page's "whole
    overlap"); 409 when an image or camera is missing."""
    pair = pair_or_404(session, pair_id)
    try:
        left, right = (
            open_product(pair_product(session, product_id), settings.allowed_roots)
            for product_id in (pair.left_id, pair.right_id)
        )
        left_ring, right_ring = overlap_outline(left, right, matched_shift(left, right))
    except OhrcError as exc:
        raise HTTPException(409, str(exc)) from None
    return OverlapOut(left=left_ring, right=right_ring, whole_window=ring_window(left_ring, left))
