"""The DEMs the application knows, by id, and the files the ids resolve to.

Ids (the only way the API names a DEM; no path ever comes from a client):

- ``job:<job id>:<stage>``: ``<data dir>/jobs/<job id>/<stage folder>/dem.tif`` of a finished
  stage (its ``done.json`` written) of a catalogued job; the stage folders are those of the
  job pipeline (``60-grid``, ``70-align``, ``75-offset``, ``80-fill``, ``90-mosaic``...), or
  of the job's own kind (a mosaic job's ``90-mosaic``, ``pipeline.pipelines.mosaic``); compared by
  default with the job spec's ``reference_dtm``;
- ``mosaic:<file stem>``: ``<data dir>/mosaics/<stem>.tif``;
- ``dtm:<id>``: a catalogued reference DTM (``server.core.models.ReferenceDtm``).

Every id resolves to a file inside the data directory, or to a catalogued DTM path.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from pipeline.stage import read_done
from server.core.models import Job, ReferenceDtm
from server.core.paths import is_inside
from server.jobs.files import JOB_ID
from server.jobs.pipelines import kind_pipeline

DEM_FILE = "dem.tif"
MAX_DEM_ID = 300
"""Longest DEM id (a job id and stage name, a file stem, a number): longer ones name none."""
MOSAIC_STEM = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
KINDS = ("job", "mosaic", "dtm")


class DemNotFound(LookupError):
    """No DEM has this id (the API answers 404 with the text)."""


@dataclass(frozen=True)
class DemRef:
    """A DEM the application knows: id, kind (job, mosaic, dtm), label, file, and the
    reference it is compared with by default (``reference_id`` is a ``dtm:<id>`` when the
    reference is catalogued)."""

    id: str
    kind: str
    label: str
    path: Path
    job_id: str | None = None
    stage: str | None = None
    reference_path: Path | None = None
    reference_id: str | None = None

    @property
    def job_dir(self) -> Path | None:
        """The job folder of a job DEM (None otherwise)."""
        return self.path.parents[1] if self.kind == "job" else None


def list_dems(session: Session, data_dir: Path, folders: Mapping[str, str]) -> list[DemRef]:
    """Every DEM: the finished stage DEMs of each job (newest job first), the mosaics,
    then the reference DTMs. ``folders`` maps the job pipeline's stage names to folders."""
    dems = []
    for job in session.scalars(select(Job).order_by(Job.created_at.desc(), Job.id)):
        dems += [
            _job_dem(session, data_dir, job, stage, folder)
            for stage, folder in _stage_folders(job, folders).items()
            if _finished_dem(data_dir / "jobs" / job.id / folder)
        ]
    mosaics = data_dir / "mosaics"
    if mosaics.is_dir():
        dems += [
            _mosaic_dem(path)
            for path in sorted(mosaics.glob("*.tif"))
            if MOSAIC_STEM.match(path.stem)
        ]
    for row in session.scalars(select(ReferenceDtm).order_by(ReferenceDtm.path)):
        if Path(row.path).is_file():
            dems.append(_dtm_dem(row))
    return dems


def resolve_dem(
    session: Session, data_dir: Path, folders: Mapping[str, str], dem_id: str
) -> DemRef:
    """The DEM of ``dem_id``; DemNotFound saying what ids look like otherwise (an id too
    long to name one included: it is not looked up on disk)."""
    kind, _, rest = dem_id.partition(":") if len(dem_id) <= MAX_DEM_ID else ("", "", "")
    dem = None
    if kind == "job":
        job_id, _, stage = rest.partition(":")
        job = session.get(Job, job_id) if JOB_ID.match(job_id) else None
        folder = _stage_folders(job, folders).get(stage) if job is not None else None
        if job is not None and folder and _finished_dem(data_dir / "jobs" / job_id / folder):
            dem = _job_dem(session, data_dir, job, stage, folder)
    elif kind == "mosaic" and MOSAIC_STEM.match(rest) and len(rest) <= 200:
        path = data_dir / "mosaics" / f"{rest}.tif"
        if path.is_file() and is_inside(path.resolve(), [data_dir.resolve()]):
            dem = _mosaic_dem(path)
    elif kind == "dtm" and rest.isdigit():
        row = session.get(ReferenceDtm, int(rest))
        if row is not None and Path(row.path).is_file():
            dem = _dtm_dem(row)
    if dem is None:
        shown = dem_id if len(dem_id) <= 80 else f"{dem_id[:60]}... ({len(dem_id)} characters)"
        raise DemNotFound(
            f"no DEM {shown!r}: ids are job:<job id>:<stage>, "
            "mosaic:<name> or dtm:<id>; list them with GET /api/dems"
        )
    return dem


def resolve_reference(
    session: Session, data_dir: Path, folders: Mapping[str, str], reference: str | int
) -> DemRef:
    """A raster to compare with: any DEM id, or a bare reference DTM id (``3`` = ``dtm:3``)."""
    text = str(reference)
    return resolve_dem(session, data_dir, folders, f"dtm:{text}" if text.isdigit() else text)


def validation_figures(dem: DemRef) -> dict | None:
    """The validation figures of a job DEM's job (``95-validate/figures.json``), if any."""
    path = dem.job_dir / "95-validate" / "figures.json" if dem.job_dir else None
    if path is None or not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


def _stage_folders(job: Job, folders: Mapping[str, str]) -> Mapping[str, str]:
    """The stage folders of the job: its own kind's, else the job pipeline's."""
    own = kind_pipeline(job.spec)
    return own.folders if own else folders


def _finished_dem(stage_dir: Path) -> bool:
    """Whether a job stage folder holds a finished DEM that resolves inside the job folders
    (a link leading out is not a job's DEM)."""
    dem = stage_dir / DEM_FILE
    jobs = stage_dir.parent.parent.resolve()
    return dem.is_file() and is_inside(dem.resolve(), [jobs]) and read_done(stage_dir) is not None


def _job_dem(session: Session, data_dir: Path, job: Job, stage: str, folder: str) -> DemRef:
    reference = job.spec.get("reference_dtm")
    row = None
    if reference:
        row = session.scalars(select(ReferenceDtm).where(ReferenceDtm.path == reference)).first()
    subject = f"mosaic {job.name}" if job.kind == "mosaic" else f"{job.left_id} / {job.right_id}"
    return DemRef(
        id=f"job:{job.id}:{stage}",
        kind="job",
        label=f"{subject} ({stage}, job {job.id[:8]})",
        path=data_dir / "jobs" / job.id / folder / DEM_FILE,
        job_id=job.id,
        stage=stage,
        reference_path=Path(row.path) if row else None,
        reference_id=f"dtm:{row.id}" if row else None,
    )


def _mosaic_dem(path: Path) -> DemRef:
    return DemRef(id=f"mosaic:{path.stem}", kind="mosaic", label=f"mosaic {path.stem}", path=path)


def _dtm_dem(row: ReferenceDtm) -> DemRef:
    return DemRef(
        id=f"dtm:{row.id}",
        kind="dtm",
        label=f"reference DTM {Path(row.path).name}",
        path=Path(row.path),
    )
