"""Job folders (``<data dir>/jobs/<job-id>/``, docs/architecture.md, Data on disk): the
log, the finished stages' ``done.json`` records, and the artifacts the API lists and serves.

Artifacts are the files of the job folder except work in progress (``*.partial`` folders,
hidden temporary files). A requested artifact path is resolved (following symbolic links)
and served only when it lies inside both the job folder and the data directory
(``server.core.paths``).
"""

from __future__ import annotations

import re
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.stage import read_done
from server.core.paths import PathRefused, resolve_relative

JOB_ID = re.compile(r"^[0-9a-f]{32}$")
BYTES_PER_WINDOW_PIXEL = 64
"""Disk a job folder takes per pixel of its left window (bytes). Measured: 45.5 for the
stages crop to grid (a 2048 x 2048 window: 190 MB; 256 x 320 on the tiny archive: 41),
rounded up for the stages that follow the grid."""
JOB_BASE_BYTES = 1_000_000
"""Disk a job folder takes whatever its window: job.json, log.txt, done.json records."""
TRASH_PREFIX = ".deleting-"


class ArtifactError(LookupError):
    """The requested file is not an artifact of the job (absent, or outside its folder)."""


class DiskSpaceError(OSError):
    """The data directory has less free disk than a job needs."""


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


def estimated_job_bytes(spec: dict[str, Any]) -> int:
    """Disk the job folder of ``spec`` will need (bytes), from its left window's pixels."""
    _x, _y, width, height = spec["left_window"]
    return JOB_BASE_BYTES + BYTES_PER_WINDOW_PIXEL * int(width) * int(height)


DATA_DIR_ADVICE = "or set OHRC_DATA_DIR to a folder on a larger disk"
"""The end of the disk message where the data directory holds the job folders."""


def check_free_space(folder: Path, need: int, reserve: int, advice: str = DATA_DIR_ADVICE) -> None:
    """Raise DiskSpaceError, with both figures and what to do (``advice`` ends it), unless
    the file system of ``folder`` (or of its nearest existing parent) has ``need`` bytes
    free beyond the ``reserve`` kept for the catalog and other jobs."""
    free = shutil.disk_usage(_existing(folder)).free
    if free < need + reserve:
        raise DiskSpaceError(
            f"not enough free disk for the job in {folder}: {_size(free)} free, the job "
            f"needs about {_size(need)} (its estimate) and {_size(reserve)} must stay free "
            f"(OHRC_MIN_FREE_BYTES): free some space (ohrc prune), choose a smaller window "
            f"{advice}"
        )


def _existing(path: Path) -> Path:
    """``path``, or its nearest parent that exists (a folder not created yet)."""
    path = Path(path).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _size(count: int) -> str:
    return f"{count:,} bytes ({count / 1e9:.2f} GB)"


def folder_bytes(folder: Path) -> int:
    """Total size of the files under ``folder`` (0 when it does not exist), bytes."""
    if not folder.is_dir():
        return 0
    return sum(path.lstat().st_size for path in folder.rglob("*") if not path.is_dir())


def set_aside(job_dir: Path) -> Path | None:
    """Rename the job folder to a hidden name beside it (one atomic rename), so that it
    disappears at once; the new path, or None when the folder does not exist."""
    if not job_dir.exists():
        return None
    trash = job_dir.with_name(TRASH_PREFIX + job_dir.name)
    shutil.rmtree(trash, ignore_errors=True)  # left by a removal that was interrupted
    job_dir.rename(trash)
    return trash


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
    file inside the job folder and the data directory once links are resolved (the checks
    of ``server.core.paths.resolve_relative``)."""
    try:
        path = resolve_relative(relative, job_dir, (data_dir,), "artifact path")
    except PathRefused as exc:
        raise ArtifactError(
            f"{exc}: no such artifact of job {job_dir.name}, list them with "
            f"GET /api/jobs/{job_dir.name}/artifacts"
        ) from None
    if _is_work_in_progress(path.relative_to(job_dir.resolve())):
        raise ArtifactError(f"{relative!r} in job {job_dir.name} is still being written")
    return path
