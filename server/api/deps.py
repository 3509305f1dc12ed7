"""What the routers share (docs/architecture.md, Layers): the FastAPI dependencies of a
request (its database session, the application's settings and the job pipeline), the
lookups and query parsing several routers answer with (``pair_or_404``, ``parse_bbox``),
and queueing a prepared job (``queue_job``, ``refused``, ``NO_DISK``: the jobs and mosaics
routers). No router imports another."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from sqlalchemy.orm import Session

from pipeline.errors import OhrcError
from pipeline.geometry.geodesy import LonLatBox
from server.api.errors import ErrorOut
from server.catalog.tiling import TileRangeError
from server.core.file_access import FileRefused, real_file
from server.core.models import Pair, Product
from server.core.paths import PathRefused
from server.core.settings import Settings
from server.jobs import queue
from server.jobs.detail import job_detail
from server.jobs.files import ArtifactError, DiskSpaceError, check_free_space, job_folder
from server.jobs.pipelines import JobPipeline, default_pipeline, pipeline_of
from server.jobs.schemas import JobDetail
from server.jobs.submit import JobRequestError, PreparedJob
from server.review.dems import DemNotFound, DemRef, resolve_dem
from server.review.rasters import ReviewError


def get_session(request: Request) -> Iterator[Session]:
    """FastAPI dependency: one session per request, closed afterwards."""
    with request.app.state.sessionmaker() as session:
        yield session


SessionDep = Annotated[Session, Depends(get_session, scope="function")]
"""Route parameter annotation for the request's database session: closed (its connection
back in the pool) as soon as the route function has returned and its answer is encoded,
before the answer is sent, so a download or a stream holds no connection."""


def get_settings(request: Request) -> Settings:
    """FastAPI dependency: the settings the application was created with."""
    return request.app.state.settings


SettingsDep = Annotated[Settings, Depends(get_settings)]
"""Route parameter annotation for the application's settings."""


def get_pipeline(request: Request) -> JobPipeline:
    """The pipeline jobs run: ``app.state.job_pipeline``, by default the stereo pipeline
    (``pipeline.pipelines.stereo``)."""
    if getattr(request.app.state, "job_pipeline", None) is None:
        request.app.state.job_pipeline = default_pipeline()
    return request.app.state.job_pipeline


PipelineDep = Annotated[JobPipeline, Depends(get_pipeline)]


@contextmanager
def answers() -> Iterator[None]:
    """Turn review errors into HTTP answers: 404 for unknown DEMs and tiles, 409 for a
    file leading outside the allowed folders, 422 for requests the rasters cannot answer
    (the pipeline's OhrcError included)."""
    try:
        yield
    except (DemNotFound, TileRangeError) as exc:
        raise HTTPException(404, str(exc)) from None
    except FileRefused as exc:
        raise HTTPException(409, str(exc)) from None
    except (ReviewError, OhrcError) as exc:
        raise HTTPException(422, str(exc)) from None


def get_dem(
    dem_id: str, session: SessionDep, settings: SettingsDep, pipeline: PipelineDep
) -> DemRef:
    """The DEM named in the path (404 unless the app knows it; 409 when its file now
    leads outside the archive roots and the data directory)."""
    with answers():
        dem = resolve_dem(session, settings.data_dir, pipeline.folders, dem_id)
        real_file(dem.path, settings.allowed_roots, "DEM")
        return dem


DemDep = Annotated[DemRef, Depends(get_dem)]
"""Route parameter annotation for the DEM named by the path's ``dem_id``."""


def wake_worker(request: Request) -> None:
    """Wake the application's embedded worker, if it has one, to look for queued jobs."""
    worker = getattr(request.app.state, "job_worker", None)
    if worker is not None:
        worker.wake()


def job_folder_or_404(settings: Settings, job_id: str) -> Path:
    """The folder of job ``job_id`` under the data directory; HTTP 404 for an id that cannot
    name one."""
    try:
        return job_folder(settings.data_dir, job_id)
    except ArtifactError as exc:
        raise HTTPException(404, str(exc)) from exc


def parse_bbox(text: str) -> LonLatBox:
    """``lon_min,lat_min,lon_max,lat_max`` in degrees (0..360 east); lon_min > lon_max is a box
    across the 0/360 seam. Raises HTTP 422 with the expected form otherwise."""
    try:
        lon_min, lat_min, lon_max, lat_max = (float(part) for part in text.split(","))
    except ValueError:
        lon_min = lat_min = lon_max = lat_max = float("nan")
    if not (0 <= lon_min <= 360 and 0 <= lon_max <= 360 and -90 <= lat_min <= lat_max <= 90):
        raise HTTPException(
            422,
            f"bbox {text!r} must be lon_min,lat_min,lon_max,lat_max with longitudes 0..360 east "
            "and -90 <= lat_min <= lat_max <= 90 (lon_min > lon_max crosses 0/360)",
        )
    return LonLatBox(lon_min, lon_max, lat_min, lat_max)


def unknown_pair(pair_id: int) -> HTTPException:
    """HTTP 404 naming the pair id and where to list pairs."""
    return HTTPException(404, f"no pair {pair_id} in the catalog: list pairs with GET /api/pairs")


def pair_or_404(session: Session, pair_id: int) -> Pair:
    """The catalogued pair; HTTP 404 naming the id otherwise."""
    pair = session.get(Pair, pair_id)
    if pair is None:
        raise unknown_pair(pair_id)
    return pair


def pair_product(session: Session, product_id: str) -> Product:
    """A product a catalogued pair names (its foreign key keeps the product catalogued);
    HTTP 404 should it be missing all the same."""
    product = session.get(Product, product_id)
    if product is None:
        raise HTTPException(404, f"no product {product_id!r} in the catalog")
    return product


NO_DISK: dict[int | str, dict[str, Any]] = {
    507: {"model": ErrorOut, "description": "too little free disk for the job"}
}
"""The answer of a route that queues a job when the disk it needs is not free."""


def check_disk(settings: Settings, spec: dict, pipeline: JobPipeline) -> None:
    """507 when the data directory lacks the disk the job needs (both figures said)."""
    need = pipeline_of(spec, pipeline).disk_bytes(spec)
    try:
        check_free_space(settings.data_dir, need, settings.min_free_bytes)
    except DiskSpaceError as exc:
        raise HTTPException(507, str(exc)) from None


def refused(exc: JobRequestError | PathRefused) -> RequestValidationError:
    """The 422 answer naming the request field at fault (a FileRefused names its field; any
    other PathRefused is about the reference DTM)."""
    field = getattr(exc, "field", None)
    parts = tuple(int(p) if p.isdigit() else p for p in field.split(".")) if field else ()
    loc = getattr(exc, "loc", parts or ("reference_dtm",))
    return RequestValidationError(
        [{"type": "value_error", "loc": ("body", *loc), "msg": str(exc), "input": None}]
    )


def queue_job(
    prepared: PreparedJob,
    request: Request,
    session: Session,
    settings: Settings,
    pipeline: JobPipeline,
) -> JobDetail:
    """Queue a prepared job (507 when the disk it needs is not free), wake the embedded
    worker, and return the job's detail."""
    check_disk(settings, prepared.spec, pipeline)
    job = queue.submit(
        session,
        prepared.spec,
        prepared.left_id,
        prepared.right_id,
        prepared.pair_id,
        prepared.selection,
    )
    wake_worker(request)
    return job_detail(job, job_folder_or_404(settings, job.id), pipeline_of(job.spec, pipeline))
