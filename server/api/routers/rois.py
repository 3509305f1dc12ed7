"""Saved regions of interest of a pair: named crop windows to reuse on the pair page."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Response
from sqlalchemy import select

from pipeline.errors import OhrcError
from server.api.deps import SessionDep, pair_or_404, pair_product
from server.api.schemas import RoiIn, RoiOut
from server.catalog.checks import checked_window
from server.core.models import Roi, utc_now

router = APIRouter(prefix="/pairs/{pair_id}/rois", tags=["rois"])


@router.get("", response_model=list[RoiOut])
def list_rois(pair_id: int, session: SessionDep) -> list[RoiOut]:
    """The pair's saved ROIs, oldest first; 404 for an unknown pair."""
    pair_or_404(session, pair_id)
    rows = session.scalars(select(Roi).where(Roi.pair_id == pair_id).order_by(Roi.id))
    return [RoiOut.model_validate(row) for row in rows]


@router.post("", status_code=201, response_model=RoiOut)
def save_roi(pair_id: int, body: RoiIn, session: SessionDep) -> RoiOut:
    """Save an ROI; 422 when a window is outside its image (the left window on the left
    product, the right one on the right product) or has zero size."""
    pair = pair_or_404(session, pair_id)
    for name, product_id in (("left_window", pair.left_id), ("right_window", pair.right_id)):
        values = getattr(body, name)
        if values is not None:
            try:
                checked_window(values, pair_product(session, product_id), name)
            except OhrcError as exc:
                raise HTTPException(422, str(exc)) from None
    roi = Roi(
        pair_id=pair_id,
        name=body.name,
        left_window=body.left_window,
        right_window=body.right_window,
        created_at=utc_now(),
    )
    session.add(roi)
    session.commit()
    return RoiOut.model_validate(roi)


@router.delete("/{roi_id}", status_code=204)
def delete_roi(pair_id: int, roi_id: int, session: SessionDep) -> Response:
    """Delete a saved ROI; 404 when the pair has no ROI of that id."""
    pair_or_404(session, pair_id)
    roi = session.get(Roi, roi_id)
    if roi is None or roi.pair_id != pair_id:
        raise HTTPException(
            404, f"pair {pair_id} has no ROI {roi_id}: list them with GET /api/pairs/{pair_id}/rois"
        )
    session.delete(roi)
    session.commit()
    return Response(status_code=204)
