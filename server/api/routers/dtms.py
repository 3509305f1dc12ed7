"""Reference DTMs (LRO NAC GeoTIFFs) known to the catalog."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import select

from server.api.deps import SessionDep
from server.api.schemas import ReferenceDtmOut
from server.core.models import ReferenceDtm

router = APIRouter(prefix="/reference-dtms", tags=["reference DTMs"])


@router.get("", response_model=list[ReferenceDtmOut])
def list_reference_dtms(session: SessionDep) -> list[ReferenceDtmOut]:
    """Every reference DTM, by path."""
    rows = session.scalars(select(ReferenceDtm).order_by(ReferenceDtm.path))
    return [ReferenceDtmOut.model_validate(row) for row in rows]
