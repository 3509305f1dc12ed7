"""Validating a job's DEM later against a catalogued DTM: a new job over the same pair and
windows whose spec names that DTM and which runs the stages from align to validate
(``ALIGN..VALIDATE``) on the source job's finished stages up to grid, hard-linked into its
folder (no disk, no recomputation of the matching and triangulation).

The seeded folder is built under a hidden name in ``<data dir>/jobs`` and renamed to the
new job's id right after it is queued; should a worker claim the job first and write its
folder, the seed is merged into it, and a job that started before that fails asking for
the grid stage's output, which a retry then finds.
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from pipeline.stage import read_done
from server.core.models import Job
from server.jobs import queue
from server.review.rasters import ReviewError

SEEDED = ("crop", "match", "bundle", "stereo", "triangulate", "grid")
"""The stages before align whose folders a validation job takes from its source job."""
SELECTION = "align..validate"


def validation_spec(source: Job, reference_path: str) -> dict[str, Any]:
    """The source job's spec with ``reference_dtm`` set (the stage range is the job's)."""
    if source.kind != "stereo":
        raise ReviewError(f"job {source.id} is a {source.kind} job: validate a stereo job's DEM")
    spec = {key: value for key, value in source.spec.items() if key != "stages"}
    spec["reference_dtm"] = reference_path
    return spec


def check_seedable(data_dir: Path, source: Job, folders: Mapping[str, str]) -> None:
    """ReviewError naming the stages up to grid the source job has not finished."""
    source_dir = data_dir / "jobs" / source.id
    unfinished = [name for name in SEEDED if read_done(source_dir / folders[name]) is None]
    if unfinished:
        raise ReviewError(
            f"job {source.id} has not finished {', '.join(unfinished)}: a validation job "
            "reuses its stages up to grid"
        )


def submit_validation(
    session: Session,
    data_dir: Path,
    source: Job,
    spec: dict[str, Any],
    folders: Mapping[str, str],
) -> Job:
    """Queue the validation job of ``source`` with the validated ``spec``, its folder
    seeded with the source's finished stages up to grid (``check_seedable`` first)."""
    check_seedable(data_dir, source, folders)
    jobs = data_dir / "jobs"
    source_dir = jobs / source.id
    seed = jobs / f".seed-{uuid.uuid4().hex}"
    try:
        for name in SEEDED:
            shutil.copytree(source_dir / folders[name], seed / folders[name], copy_function=os.link)
        job = queue.submit(
            session, spec, source.left_id, source.right_id, source.pair_id, SELECTION
        )
        _place(seed, jobs / job.id)
    finally:
        shutil.rmtree(seed, ignore_errors=True)
    return job


def _place(seed: Path, target: Path) -> None:
    """Rename the seed to the job's folder, or merge it into a folder a worker made."""
    try:
        seed.rename(target)
    except OSError:
        shutil.copytree(seed, target, copy_function=os.link, dirs_exist_ok=True)
