"""Job folders (``<data dir>/jobs/<job-id>/``, DESIGN section 3): the log, the finished
stages' ``done.json`` records, and the artifacts the API lists and serves.

Artifacts are the files of the job folder except work in progress (``*.partial`` folders,
hidden temporary files). A requested artifact path is resolved (following symbolic links)
and served only when it lies inside both the job folder and the data directory.
"""
from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.stage import read_done

JOB_ID = re.compile(r"^[0-9a-f]{32}$")


class ArtifactError(LookupError):
    """The requested file is not an artifact of the job (absent, or outside its folder)."""


@dataclass(frozen=True)
class Artifact:
    """One file of a job folder: its path relative to the folder, size and mtime (s)."""

    path: str
    size: int
    modified: float


def job_folder(data_dir: Path, job_id: str) -> Path:
    """The folder of job ``job_id`` (which must be a job id, never a path)."""
    if not JOB_ID.match(job_id):
        raise ArtifactError(f"{job_id!r} is not a job id (32 hexadecimal digits)")
    return data_dir / "jobs" / job_id


def append_log(job_dir: Path, message: str, level: str = "INFO") -> None:
    """Add a line to the job's ``log.txt`` in the format of the pipeline's own lines."""
    job_dir.mkdir(parents=True, exist_ok=True)
    now = time.time()
    stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(now))
    with (job_dir / "log.txt").open("a", encoding="utf-8") as log:
        log.write(f"{stamp},{int(now % 1 * 1000):03d} {level} {message}\n")


def finished_stages(job_dir: Path, folders: dict[str, str]) -> dict[str, dict[str, Any]]:
    """The ``done.json`` of each finished stage, by stage name (``folders``: name -> folder)."""
    found = {}
    for name, folder in folders.items():
        done = read_done(job_dir / folder)
        if done is not None:
            found[name] = done
    return found


def _is_work_in_progress(relative: Path) -> bool:
    return any(part.endswith(".partial") or part.startswith(".") for part in relative.parts)


def list_artifacts(job_dir: Path) -> list[Artifact]:
    """Every finished file of the job folder, by path."""
    if not job_dir.is_dir():
        return []
    artifacts = []
    for path in sorted(job_dir.rglob("*")):
        relative = path.relative_to(job_dir)
        if path.is_file() and not path.is_symlink() and not _is_work_in_progress(relative):
            stat = path.stat()
            artifacts.append(Artifact(relative.as_posix(), stat.st_size, stat.st_mtime))
    return artifacts


def resolve_artifact(data_dir: Path, job_dir: Path, relative: str) -> Path:
    """The file ``relative`` names in the job folder; ArtifactError unless it is a finished
    file inside the job folder and the data directory once links are resolved."""
    path = (job_dir / relative).resolve()
    inside = all(path.is_relative_to(root.resolve()) for root in (data_dir, job_dir))
    if not inside or not path.is_file() or _is_work_in_progress(
            path.relative_to(job_dir.resolve())):
        raise ArtifactError(f"no artifact {relative!r} in job {job_dir.name}: list them with "
                            f"GET /api/jobs/{job_dir.name}/artifacts")
    return path
