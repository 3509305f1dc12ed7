"""The job detail: the row's state and progress with each stage's ``done.json`` figures."""

from __future__ import annotations

from pathlib import Path

from pipeline.stage import stage_range
from server.core.models import Job, utc_now
from server.jobs.files import finished_stages
from server.jobs.pipelines import JobPipeline
from server.jobs.queue import FAILED, RUNNING
from server.jobs.schemas import JobDetail, JobOut, StageOut, StageState


def job_detail(job: Job, job_dir: Path, pipeline: JobPipeline) -> JobDetail:
    """The job, its spec, and every stage of the pipeline with its state and figures."""
    done = finished_stages(job_dir, pipeline.folders)
    selected = {stage.name for stage in stage_range(list(pipeline.stages), job.selection)}
    stages = []
    for stage in pipeline.stages:
        record = done.get(stage.name)
        state = _stage_state(job, stage.name, record is not None, stage.name in selected)
        seconds = record["seconds"] if record else None
        if state == "running" and job.stage_started_at is not None:
            seconds = (utc_now() - job.stage_started_at).total_seconds()
        fraction = job.stage_progress.get(stage.name, 1.0 if record else 0.0)
        stages.append(
            StageOut(
                name=stage.name,
                folder=stage.folder,
                state=state,
                fraction=fraction,
                seconds=seconds,
                finished=record.get("finished") if record else None,
                parameters=record.get("parameters") if record else None,
                figures=record.get("figures") if record else None,
            )
        )
    base = JobOut.model_validate(job).model_dump()
    return JobDetail(**base, spec=job.spec, stages=stages)


def _stage_state(job: Job, name: str, finished: bool, selected: bool) -> StageState:
    if job.state == RUNNING and job.stage == name and not finished:
        return "running"
    if job.state == FAILED and job.error_stage == name:
        return "failed"
    if finished:
        return "done"
    return "pending" if selected else "not selected"
