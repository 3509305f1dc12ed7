"""The pipelines jobs run, as the queue, the worker and the API see them (``JobPipeline``):
the stereo pipeline (``default_pipeline``: ``pipeline.pipelines.stereo``) unless the
application or the worker is given another, and the pipelines of jobs of other kinds
(``kind_pipeline``: a mosaic job runs ``pipeline.pipelines.mosaic``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pipeline.stage import Stage
from server.core.models import job_kind
from server.jobs.files import JOB_BASE_BYTES, estimated_job_bytes

Runner = Callable[..., dict[str, dict[str, Any]]]
"""``run(spec, job_dir, *, selection, progress, cancelled, client)``, as
``pipeline.pipelines.stereo.run_pipeline``; it must be picklable (a module-level function or a
``functools.partial`` of one)."""


@dataclass(frozen=True)
class JobPipeline:
    """The stages jobs run (names and folders, for validation and the job detail), the
    spec validation, the function that runs them in the job process, the module that
    defines them (which the job processes' fork server imports once), and the disk a
    job's folder will need (bytes, from its spec)."""

    stages: tuple[Stage, ...]
    validate: Callable[[dict[str, Any]], dict[str, Any]]
    run: Runner
    module: str = "pipeline.pipelines.stereo"
    disk_bytes: Callable[[dict[str, Any]], int] = estimated_job_bytes

    @property
    def folders(self) -> dict[str, str]:
        """Stage name -> folder in the job directory."""
        return {stage.name: stage.folder for stage in self.stages}


def default_pipeline() -> JobPipeline:
    """The stereo pipeline of ``pipeline.pipelines.stereo``."""
    from pipeline.pipelines.stereo import STAGES, run_pipeline, validate_spec

    return JobPipeline(tuple(STAGES), validate_spec, run_pipeline)


def mosaic_job_bytes(spec: dict[str, Any]) -> int:
    """Disk the folder of a mosaic job will need (bytes): the base figure and its rasters'
    (``pipeline.pipelines.mosaic.estimated_bytes``)."""
    from pipeline.pipelines.mosaic import estimated_bytes

    return JOB_BASE_BYTES + estimated_bytes(spec)


@functools.cache
def mosaic_pipeline() -> JobPipeline:
    """The pipeline of mosaic jobs, ``pipeline.pipelines.mosaic`` (imported when first
    needed: job processes of stereo jobs never load it)."""
    from pipeline.pipelines import mosaic

    return JobPipeline(
        mosaic.STAGES,
        mosaic.validate_mosaic_spec,
        mosaic.run_mosaic,
        mosaic.__name__,
        mosaic_job_bytes,
    )


def kind_pipeline(spec: dict[str, Any]) -> JobPipeline | None:
    """The pipeline of a job of another kind than stereo, None for a stereo job: a mosaic
    job runs ``mosaic_pipeline`` whichever stereo pipeline the worker or the app was given."""
    if job_kind(spec) != "mosaic":
        return None
    return mosaic_pipeline()


def pipeline_of(spec: dict[str, Any], stereo: JobPipeline) -> JobPipeline:
    """The pipeline that runs (and describes) a job of ``spec``; ``stereo`` for a stereo job."""
    return kind_pipeline(spec) or stereo
