"""The files a review DEM offers for download, under names that say what they are:
``<pair>_<window>_<layer>.tif`` for a job's most finished DEM (pair ``pair<id>``, or the
two product ids when the job has no catalogued pair; window the left crop window
``x-y-width-height`` in pixels), ``<pair>_<window>_<stage>_<layer>.tif`` for its earlier
stages' DEMs, ``<id>_<layer>.tif`` for a mosaic's or a reference DTM's.

Layers: ``dem`` (the DEM itself), ``ortho`` (the job's ortho image on the DEM's grid, or
the grid stage's), ``difference`` (the validate stage's DEM - reference, m).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from server.core.models import Job
from server.review.dems import DemRef
from server.review.scene import ortho_path

LAYERS = ("dem", "ortho", "difference")
FINISHED_FIRST = ("mosaic", "fill", "offset", "align", "grid")
"""Stages whose DEM a job offers, most finished first (as the review page picks them)."""
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")


@dataclass(frozen=True)
class Download:
    """One downloadable file: its layer, path on disk and the name it is offered as."""

    layer: str
    path: Path
    name: str


def downloads(dem: DemRef, job: Job | None, folders: Mapping[str, str]) -> list[Download]:
    """The DEM's downloadable files that exist, in ``LAYERS`` order (``folders``: the job's
    stage folders by stage name)."""
    files: dict[str, Path | None] = {"dem": dem.path, "ortho": ortho_path(dem)}
    if dem.job_dir is not None:
        files["difference"] = dem.job_dir / "95-validate" / "difference.tif"
    stem = _stem(dem, job, folders)
    return [
        Download(layer, path, f"{stem}_{layer}.tif")
        for layer, path in files.items()
        if path is not None and path.is_file()
    ]


def _stem(dem: DemRef, job: Job | None, folders: Mapping[str, str]) -> str:
    if job is None or job.kind == "mosaic":
        return _UNSAFE.sub("_", dem.id.replace(":", "_"))
    pair = f"pair{job.pair_id}" if job.pair_id is not None else f"{job.left_id}_{job.right_id}"
    window = job.spec.get("left_window")
    where = "-".join(str(int(v)) for v in window) if window else "full"
    stage = "" if _most_finished(dem, folders) else f"_{dem.stage}"
    return _UNSAFE.sub("_", f"{pair}_{where}{stage}")


def _most_finished(dem: DemRef, folders: Mapping[str, str]) -> bool:
    """Whether no stage after the DEM's (in FINISHED_FIRST) left a DEM in the job folder."""
    if dem.job_dir is None or dem.stage not in FINISHED_FIRST:
        return True
    later = FINISHED_FIRST[: FINISHED_FIRST.index(dem.stage)]
    return not any(
        (dem.job_dir / folders[stage] / "dem.tif").is_file() for stage in later if stage in folders
    )
