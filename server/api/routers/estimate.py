"""Processing time and output size of a job before queueing it (``server.jobs.estimate``)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from pipeline.errors import OhrcError
from pipeline.formats.product import Window
from server.api.deps import SessionDep, pair_or_404, pair_product
from server.catalog.checks import checked_window
from server.jobs.estimate import estimate
from server.jobs.schemas import EstimateIn, EstimateOut

router = APIRouter(prefix="/jobs/estimate", tags=["jobs"])


@router.post("", response_model=EstimateOut)
def estimate_job(body: EstimateIn, session: SessionDep) -> EstimateOut:
    """Seconds on this machine, bytes written, DEM size and point count for the windows;
    with ``pair_id`` the windows are checked inside the pair's images (422) and the
    images' GSDs are used, else the nominal 0.25 m. 422 for a window of zero size."""
    pair = pair_or_404(session, body.pair_id) if body.pair_id is not None else None

    def checked(values: list[int], name: str, side: str) -> Window:
        if pair is not None:
            return checked_window(values, pair_product(session, getattr(pair, side)), name)
        return _sized(Window.of(values, name), name)

    try:
        left = checked(body.left_window, "left_window", "left_id")
        right = (
            None
            if body.right_window is None
            else checked(body.right_window, "right_window", "right_id")
        )
    except OhrcError as exc:
        raise HTTPException(422, str(exc)) from None
    gsd = (pair.gsd1_m, pair.gsd2_m) if pair is not None else (None, None)
    result = estimate(
        left,
        right,
        posting_m=body.posting_m,
        matcher=body.matcher,
        alignment=body.alignment,
        gsd_m=gsd,
        tile_px=body.tile_px,
        subpixel=body.subpixel,
    )
    return EstimateOut(
        seconds=round(result.seconds, 1),
        output_bytes=result.output_bytes,
        dem_size=list(result.dem_size),
        points=result.points,
        peak_memory_bytes=result.peak_memory_bytes,
        tiles=result.tiles,
    )


def _sized(window: Window, name: str) -> Window:
    """The window, which must have pixels (no image to check it against)."""
    if window.width <= 0 or window.height <= 0:
        raise OhrcError(f"{name} {window.as_list()} has zero size")
    return window
