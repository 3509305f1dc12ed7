"""Ingestion of archive files and folders into the catalog."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request

from pipeline.errors import OhrcError
from server.api.deps import SessionDep, SettingsDep
from server.api.schemas import IngestReportOut, IngestRequest
from server.catalog.browse import browse_folder
from server.catalog.ingest import IngestPathError, ingest_paths
from server.catalog.product_camera import CameraBuilder
from server.core.limits import MAX_INGEST_FILES

router = APIRouter(prefix="/ingest", tags=["ingest"])


@router.post("", response_model=IngestReportOut)
def ingest(
    body: IngestRequest,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
) -> IngestReportOut:
    """Ingest files, folders (recursively) or a download's zip (unpacked into the first
    archive root, else ``<data dir>/archive``), building the cameras of products without an
    ISD from OHRC_KERNELS or their ``.oat`` files; 400 when a path is missing or outside the
    archive roots and the data directory (the same answer for both), 503 when OHRC_KERNELS
    holds no kernel. Bad files are reported, not raised. At most 64 paths, and 20 000
    labels and DTMs read per request (a "skipped" line says where it stopped); one ingest
    at a time (503 with Retry-After while another runs)."""
    try:
        cameras = CameraBuilder.open(settings.data_dir, settings.kernels, settings.allowed_roots)
    except OhrcError as exc:
        raise HTTPException(503, f"OHRC_KERNELS: {exc}") from exc
    try:
        report = ingest_paths(
            session,
            body.paths,
            settings.allowed_roots,
            browse_dir=browse_folder(settings.data_dir),
            cameras=cameras,
            unpack_root=settings.unpack_root,
            max_files=MAX_INGEST_FILES,
        )
    except IngestPathError as exc:
        raise HTTPException(400, str(exc)) from exc
    finally:
        request.app.state.health.stale()
    return IngestReportOut.model_validate(report)
