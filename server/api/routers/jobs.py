"""Jobs: submit (validated against the catalog and the free disk before queueing), list,
detail, live progress as server-sent events, cancel, retry, delete, the log, and the
artifacts (with HTTP range requests, for large rasters)."""

from __future__ import annotations

import re
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import FileResponse, PlainTextResponse, Response, StreamingResponse
from sqlalchemy import func, or_, select

from server.api.deps import (
    NO_DISK,
    PipelineDep,
    SessionDep,
    SettingsDep,
    check_disk,
    job_folder_or_404,
    queue_job,
    refused,
    wake_worker,
)
from server.api.errors import ErrorOut
from server.core.file_access import check_job_files
from server.core.models import Job
from server.core.paths import PathRefused, check_path_text, resolve_inside
from server.core.settings import Settings
from server.jobs import queue
from server.jobs.broadcast import GONE, TIMEOUT
from server.jobs.detail import job_detail
from server.jobs.events import job_events
from server.jobs.files import JOB_ID, ArtifactError, list_artifacts, resolve_artifact
from server.jobs.pipelines import pipeline_of
from server.jobs.schemas import (
    ArtifactOut,
    JobDetail,
    JobOut,
    JobPage,
    JobRequest,
    JobState,
    TiledStageOut,
)
from server.jobs.submit import JobRequestError, prepare
from server.jobs.tiles import tile_states

router = APIRouter(prefix="/jobs", tags=["jobs"])
FIRST_READ_S = 10.0
"""Longest an event stream waits for its job's first read before answering 503."""


def _job(session, job_id: str) -> Job:
    job = session.get(Job, job_id, populate_existing=True)
    if job is None:
        raise HTTPException(404, f"no job {job_id!r}: list jobs with GET /api/jobs")
    return job


def _check_reference_path(body: JobRequest, spec: dict, settings: Settings) -> None:
    """A reference DTM named by path (user text, unlike the catalogued files a job reads)
    must lie inside the archive roots and the data directory (PathRefused)."""
    if isinstance(body.reference_dtm, str):
        resolve_inside(spec["reference_dtm"], settings.allowed_roots, "reference_dtm")


@router.post("", status_code=201, response_model=JobDetail, responses=NO_DISK)
def submit_job(
    body: JobRequest,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    pipeline: PipelineDep,
) -> JobDetail:
    """Queue a job; 422 naming the field when the pair, a window, the reference DTM, the
    stages or a parameter is wrong (then nothing is queued). Mosaic jobs are queued with
    POST /api/mosaics."""
    try:
        if isinstance(body.reference_dtm, str):
            check_path_text(body.reference_dtm, "reference_dtm")
        prepared = prepare(session, body, pipeline)
        _check_reference_path(body, prepared.spec, settings)
        check_job_files(prepared.spec, settings.allowed_roots)
    except (JobRequestError, PathRefused) as exc:
        raise refused(exc) from exc
    return queue_job(prepared, request, session, settings, pipeline)


@router.get("", response_model=JobPage)
def list_jobs(
    session: SessionDep,
    state: Annotated[list[JobState] | None, Query(description="one or more states")] = None,
    pair_id: int | None = None,
    product: Annotated[str | None, Query(description="jobs of this product, either side")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> JobPage:
    """Jobs matching the filters, newest first, with the total number of matches."""
    query = select(Job)
    if state:
        query = query.where(Job.state.in_(state))
    if pair_id is not None:
        query = query.where(Job.pair_id == pair_id)
    if product is not None:
        query = query.where(or_(Job.left_id == product, Job.right_id == product))
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(
        query.order_by(Job.created_at.desc(), Job.id).limit(limit).offset(offset)
    )
    return JobPage(
        total=total, limit=limit, offset=offset, items=[JobOut.model_validate(row) for row in rows]
    )


@router.get("/{job_id}", response_model=JobDetail)
def get_job(
    job_id: str, session: SessionDep, settings: SettingsDep, pipeline: PipelineDep
) -> JobDetail:
    """State, current stage, progress overall and per stage, timings, each stage's figures
    and the Dask dashboard address."""
    job = _job(session, job_id)
    return job_detail(job, job_folder_or_404(settings, job_id), pipeline_of(job.spec, pipeline))


STREAM_REFUSED: dict[int | str, dict[str, Any]] = {
    429: {
        "model": ErrorOut,
        "description": "this client has the most event streams it may hold open (Retry-After)",
    },
    503: {
        "model": ErrorOut,
        "description": "the server has the most event streams it serves "
        "open, or cannot read the job now (Retry-After)",
    },
}


@router.get("/{job_id}/events", responses=STREAM_REFUSED)
async def job_event_stream(job_id: str, request: Request) -> Response:
    """Live progress as server-sent events, until the job finishes. The stream holds no
    database connection: the process's one reader of job changes wakes it
    (``server.jobs.broadcast``). 429 or 503 with Retry-After beyond the stream limits."""
    if not JOB_ID.match(job_id):
        raise HTTPException(404, f"no job {job_id[:80]!r}: list jobs with GET /api/jobs")
    watch = request.app.state.job_changes.watch(job_id)
    first = await watch.next(FIRST_READ_S)
    if first is TIMEOUT or first is GONE:
        watch.close()
        if first is TIMEOUT:
            raise HTTPException(
                503, "the job cannot be read now: retry in 2 s", headers={"Retry-After": "2"}
            )
        raise HTTPException(404, f"no job {job_id!r}: list jobs with GET /api/jobs")
    return StreamingResponse(
        job_events(request, watch, first),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )


@router.post("/{job_id}/cancel", response_model=JobOut)
def cancel_job(job_id: str, session: SessionDep) -> JobOut:
    """Cancel a queued job now, or stop a running one at its next tile (within seconds);
    409 for a finished job."""
    _job(session, job_id)
    try:
        return JobOut.model_validate(queue.cancel(session, job_id))
    except queue.JobStateError as exc:
        raise HTTPException(409, str(exc)) from exc


@router.post("/{job_id}/retry", response_model=JobOut, responses=NO_DISK)
def retry_job(
    job_id: str, request: Request, session: SessionDep, settings: SettingsDep, pipeline: PipelineDep
) -> JobOut:
    """Queue a failed or cancelled job again; it resumes after its finished stages."""
    check_disk(settings, _job(session, job_id).spec, pipeline)
    try:
        job = queue.retry(session, job_id)
    except queue.JobStateError as exc:
        raise HTTPException(409, str(exc)) from exc
    wake_worker(request)
    return JobOut.model_validate(job)


@router.delete("/{job_id}", status_code=204, response_class=Response)
def delete_job(job_id: str, session: SessionDep, settings: SettingsDep) -> Response:
    """Delete a job that is not running, with its folder; 409 while it runs (cancel it
    first), 404 for an unknown job."""
    job_folder_or_404(settings, job_id)
    try:
        queue.remove(session, job_id, settings.data_dir)
    except queue.JobNotFound as exc:
        raise HTTPException(404, str(exc)) from exc
    except queue.JobStateError as exc:
        raise HTTPException(409, str(exc)) from exc
    return Response(status_code=204)


@router.get("/{job_id}/log", response_class=PlainTextResponse)
def job_log(job_id: str, session: SessionDep, settings: SettingsDep) -> Response:
    """The job's log.txt (empty before the job starts); accepts Range to read the tail."""
    _job(session, job_id)
    folder = job_folder_or_404(settings, job_id)
    if not (folder / "log.txt").exists():
        return PlainTextResponse("")
    try:
        path = resolve_artifact(settings.data_dir, folder, "log.txt")
    except ArtifactError as exc:
        raise HTTPException(404, str(exc)) from exc
    return FileResponse(path, media_type="text/plain; charset=utf-8")


@router.get("/{job_id}/tiles", response_model=list[TiledStageOut])
def job_tiles(job_id: str, session: SessionDep, settings: SettingsDep) -> list[TiledStageOut]:
    """The tiles of the job's tiled stages and their states (empty before stereo starts)."""
    _job(session, job_id)
    return [TiledStageOut(**stage) for stage in tile_states(job_folder_or_404(settings, job_id))]


@router.get("/{job_id}/artifacts", response_model=list[ArtifactOut])
def job_artifacts(job_id: str, session: SessionDep, settings: SettingsDep) -> list[ArtifactOut]:
    """The finished files of the job folder, by path."""
    _job(session, job_id)
    return [
        ArtifactOut(
            path=a.path,
            size=a.size,
            url=f"/api/jobs/{job_id}/artifacts/{a.path}",
            modified=datetime.fromtimestamp(a.modified, UTC),
        )
        for a in list_artifacts(job_folder_or_404(settings, job_id))
    ]


@router.get("/{job_id}/artifacts/{path:path}")
def job_artifact(
    job_id: str, path: str, session: SessionDep, settings: SettingsDep
) -> FileResponse:
    """Download one artifact, named for the job (``download_name``); HTTP range requests
    return 206 with the bytes asked for."""
    job = _job(session, job_id)
    folder = job_folder_or_404(settings, job_id)
    try:
        file = resolve_artifact(settings.data_dir, folder, path)
    except ArtifactError as exc:
        raise HTTPException(404, str(exc)) from exc
    return FileResponse(file, filename=download_name(job, path, _final_dem(folder)))


@router.get("/{job_id}/report", response_class=FileResponse)
def job_report(job_id: str, session: SessionDep, settings: SettingsDep) -> FileResponse:
    """The job's report (``pipeline.pipelines.report``: geometry, vertical accuracy against
    the NAC DTM, voids, plots) as one HTML page, written into the job folder as
    ``report.html`` on first request and again once the validate stage has run anew; 409
    for a job that has not run through the validate stage."""
    from pipeline.pipelines.report import ReportError, build_report  # matplotlib

    _job(session, job_id)
    folder = job_folder_or_404(settings, job_id)
    page, figures = folder / "report.html", folder / "95-validate" / "figures.json"
    if not page.is_file() or (figures.is_file() and figures.stat().st_mtime > page.stat().st_mtime):
        try:
            build_report([folder], page)
        except ReportError as exc:
            raise HTTPException(409, f"no report for job {job_id}: {exc}") from exc
    return FileResponse(page, media_type="text/html; charset=utf-8")


def _final_dem(folder: Path) -> str | None:
    """The job's final DEM: ``dem.tif`` of its last stage folder holding one (the stage
    folders are numbered in pipeline order), relative to the job folder."""
    dems = sorted(folder.glob("[0-9]*-*/dem.tif"))
    return f"{dems[-1].parent.name}/dem.tif" if dems else None


def download_name(job: Job, path: str, final_dem: str | None) -> str:
    """The name a job's artifact downloads under: ``<pair>_<window>_`` (``pair12_0-32-256x256_``:
    the pair id and the left window x-y-widthxheight, full-image pixels), or ``mosaic-<name>_``,
    then ``dem.tif`` for the final DEM, else the stage folder and the file
    (``60-grid_ortho.tif``)."""
    window = job.spec.get("left_window")
    if job.pair_id is not None and window:
        x, y, width, height = window
        prefix = f"pair{job.pair_id}_{x}-{y}-{width}x{height}"
    else:
        prefix = "mosaic-" + re.sub(r"[^A-Za-z0-9_.-]+", "-", job.name or job.id[:8])
    return f"{prefix}_{'dem.tif' if path == final_dem else path.replace('/', '_')}"
