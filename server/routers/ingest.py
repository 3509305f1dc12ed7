"""Ingestion of archive files and folders into the catalog."""
from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException

from server.browse import browse_folder
from server.db import SessionDep
from server.ingest import IngestPathError, ingest_paths
from server.schemas import IngestReportOut, IngestRequest
from server.settings import Settings, get_settings

router = APIRouter(prefix="/api/ingest", tags=["ingest"])


@router.post("", response_model=IngestReportOut)
def ingest(
    body: IngestRequest,
    session: SessionDep,
    settings: Annotated[Settings, Depends(get_settings)],
) -> IngestReportOut:
    """Ingest files or folders (recursively); 400 when a path is missing or outside the
    archive roots and the data directory. Bad files are reported, not raised."""
    try:
        report = ingest_paths(session, body.paths, settings.allowed_roots,
                              browse_dir=browse_folder(settings.data_dir))
    except IngestPathError as exc:
        raise HTTPException(400, str(exc)) from exc
    return IngestReportOut.model_validate(report)
