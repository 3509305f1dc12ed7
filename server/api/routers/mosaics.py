"""Mosaics: queue a mosaic job blending finished DEMs (named by the ids of GET /api/dems,
highest priority first) over an optional NAC DTM (``pipeline.pipelines.mosaic``).

The job is then a job like any other (GET /api/jobs/{id}, its events, log, cancel, retry,
artifacts); once it has succeeded, its DEM is ``job:<job id>:mosaic`` in GET /api/dems.
"""

from __future__ import annotations

from fastapi import APIRouter, Request

from server.api.deps import NO_DISK, PipelineDep, SessionDep, SettingsDep, queue_job, refused
from server.jobs.schemas import JobDetail, MosaicRequest
from server.jobs.submit import JobRequestError, prepare_mosaic

router = APIRouter(prefix="/mosaics", tags=["jobs"])


@router.post(
    "", status_code=201, response_model=JobDetail, responses=NO_DISK, summary="Queue a mosaic job"
)
def submit_mosaic(
    body: MosaicRequest,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    pipeline: PipelineDep,
) -> JobDetail:
    """Queue the mosaic of ``dems`` (the first on top) over ``reference_dtm``, blended over
    ``blend_px`` cells from each DEM's edge (default 14), on the first DEM's grid at
    ``posting_m`` (default its own); DEMs in other map projections are reprojected onto
    it. 422 naming the field, with nothing queued, for an unknown or repeated DEM id, a
    reference that is not a reference DTM, a raster of another body, a name that is not a
    file stem, ``blend_px`` or ``posting_m`` not above 0, or a grid too large to build."""
    try:
        prepared = prepare_mosaic(
            session, body, settings.data_dir, pipeline.folders, settings.allowed_roots
        )
    except JobRequestError as exc:
        raise refused(exc) from exc
    return queue_job(prepared, request, session, settings, pipeline)
