"""Processing time and output size of a job before queueing it (``server.jobs.estimate``)."""
from __future__ import annotations

from fastapi import APIRouter, HTTPException

from pipeline.errors import OhrcError
from pipeline.formats.product import Window
from server.api.deps import SessionDep, pair_or_404
from server.api.schemas import EstimateIn, EstimateOut
from server.catalog.checks import checked_window
from server.core.models import Product
from server.jobs.estimate import estimate

router = APIRouter(prefix="/jobs/estimate", tags=["jobs"])


@router.post("", response_model=EstimateOut)
def estimate_job(body: EstimateIn, session: SessionDep) -> EstimateOut:
    """Seconds on this machine, bytes written, DEM size and point count for the windows;
    with ``pair_id`` the windows are checked inside the pair's images (422) and the
    images' GSDs are used, else the nominal 0.25 m. 422 for a window of zero size."""
    windows: dict[str, Window | None] = {}
    pair = pair_or_404(session, body.pair_id) if body.pair_id is not None else None
    try:
        for name, side in (("left_window", "left_id"), ("right_window", "right_id")):
            values = getattr(body, name)
            if values is None:
                windows[name] = None
            elif pair is not None:
                windows[name] = checked_window(values, session.get(Product, getattr(pair, side)),
                                               name)
            else:
                windows[name] = _sized(Window.of(values, name), name)
    except OhrcError as exc:
        raise HTTPException(422, str(exc)) from None
    gsd = (pair.gsd1_m, pair.gsd2_m) if pair is not None else (None, None)
    result = estimate(windows["left_window"], windows["right_window"], body.posting_m,
                      body.matcher, gsd)
    return EstimateOut(seconds=round(result.seconds, 1), output_bytes=result.output_bytes,
                       dem_size=list(result.dem_size), points=result.points)


def _sized(window: Window, name: str) -> Window:
    """The window, which must have pixels (no image to check it against)."""
    if window.width <= 0 or window.height <= 0:
        raise OhrcError(f"{name} {window.as_list()} has zero size")
    return window
