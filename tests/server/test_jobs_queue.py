"""The job queue with real worker processes on SQLite and PostgreSQL: atomic claims, a
killed worker's job resumed elsewhere, shutdown on SIGTERM, the concurrency limit, and the
stale-job rules."""

from __future__ import annotations

import os
import signal
import time
from datetime import timedelta
from pathlib import Path

import numpy as np
from sqlalchemy import update
from sqlalchemy.orm import Session

from jobs_pipeline import TEST_STAGES, runs
from jobs_support import job_row, job_states, start_worker, stop_worker, submit_jobs, wait_for
from pipeline.stage import run_stages
from server.core.models import Job, utc_now
from server.core.settings import Settings
from server.jobs import queue
from server.jobs.files import job_folder


def _worker_pid(job: Job) -> int:
    return int(job.worker_id.split(":")[1])


def test_four_workers_run_forty_jobs_each_exactly_once(catalog: Session, job_settings: Settings):
    ids = submit_jobs(catalog, 40)
    workers = [start_worker(job_settings) for _ in range(4)]
    try:
        wait_for(
            lambda: set(job_states(job_settings, ids)) == {"succeeded"}, 120, "40 jobs to succeed"
        )
    finally:
        errors = [stop_worker(worker) for worker in workers]
    assert [worker.returncode for worker in workers] == [0] * 4, errors
    rows = [job_row(job_settings, job_id) for job_id in ids]
    assert {row.attempts for row in rows} == {1}
    for row in rows:
        assert runs(job_folder(job_settings.data_dir, row.id)) == ["read", "smooth", "total"]
    assert len({row.worker_id for row in rows}) >= 2


def test_killed_worker_job_resumes_on_another_bit_identical(
    catalog: Session, job_settings: Settings, tmp_path: Path
):
    [job_id] = submit_jobs(catalog, 1, delay_s=0.2, band_rows=32)
    workers = {}
    for _ in range(2):
        worker = start_worker(job_settings)
        workers[worker.pid] = worker
    try:
        running = wait_for(
            lambda: (
                lambda job: (
                    job.stage == "smooth" and job.stage_progress.get("smooth", 0) > 0 and job
                )
            )(job_row(job_settings, job_id)),
            30,
            "the smooth stage to start",
        )
        victim = _worker_pid(running)
        os.kill(victim, signal.SIGKILL)
        workers.pop(victim).wait(10)
        job_dir = job_folder(job_settings.data_dir, job_id)
        first_smooth_pid = int((job_dir / "runs.txt").read_text().splitlines()[1].split()[1])
        wait_for(
            lambda: not Path(f"/proc/{first_smooth_pid}").exists(),
            10,
            "the killed worker's job process to end",
        )
        done = wait_for(
            lambda: (lambda job: job.state == "succeeded" and job)(job_row(job_settings, job_id)),
            60,
            "the job to succeed on the other worker",
        )
    finally:
        for worker in workers.values():
            stop_worker(worker)
    assert done.attempts == 2 and _worker_pid(done) != victim
    assert runs(job_dir) == ["read", "smooth", "smooth", "total"]  # read was not redone
    serial = tmp_path / "uninterrupted"
    run_stages(list(TEST_STAGES), done.spec, serial)
    for name in ("10-read/chip.npy", "20-smooth/smooth.npy"):
        assert (job_dir / name).read_bytes() == (serial / name).read_bytes()


def test_sigterm_puts_the_running_job_back_and_it_resumes(catalog: Session, job_settings: Settings):
    [job_id] = submit_jobs(catalog, 1, delay_s=0.2, band_rows=32)
    first = start_worker(job_settings)
    wait_for(lambda: job_row(job_settings, job_id).stage == "smooth", 30, "smooth to start")
    started = time.monotonic()
    stop_worker(first)
    assert first.returncode == 0 and time.monotonic() - started < 5
    job = job_row(job_settings, job_id)
    assert (job.state, job.worker_id) == ("queued", None)
    second = start_worker(job_settings)
    try:
        wait_for(lambda: job_row(job_settings, job_id).state == "succeeded", 60, "resume")
    finally:
        stop_worker(second)
    assert runs(job_folder(job_settings.data_dir, job_id)) == ["read", "smooth", "smooth", "total"]


def test_a_worker_runs_at_most_its_concurrency(catalog: Session, job_settings: Settings):
    ids = submit_jobs(catalog, 4, delay_s=0.1, band_rows=64)
    worker = start_worker(job_settings, concurrency=2)
    peak = 0
    try:
        deadline = time.monotonic() + 60
        while set(states := job_states(job_settings, ids)) != {"succeeded"}:
            assert time.monotonic() < deadline, states
            peak = max(peak, states.count("running"))
            time.sleep(0.05)
    finally:
        stop_worker(worker)
    assert peak == 2


def _make_stale(session: Session, job_id: str, **values) -> None:
    values = {"worker_id": "gone:1:x", **values}
    session.execute(
        update(Job)
        .where(Job.id == job_id)
        .values(state="running", heartbeat_at=utc_now() - timedelta(hours=1), **values)
    )
    session.commit()


def test_stale_jobs_are_requeued_cancelled_or_failed(catalog: Session, job_settings: Settings):
    requeued, cancelled, exhausted = submit_jobs(catalog, 3)
    _make_stale(catalog, requeued, attempts=1, stage="smooth")
    _make_stale(catalog, cancelled, attempts=1, cancel_requested=True)
    _make_stale(catalog, exhausted, attempts=job_settings.jobs.max_attempts, stage="smooth")
    claimed = queue.claim(catalog, "me:2:y", job_settings.jobs)
    assert claimed.id == requeued and claimed.attempts == 2
    assert job_row(job_settings, cancelled).state == "cancelled"
    failed = job_row(job_settings, exhausted)
    assert (failed.state, failed.error_stage) == ("failed", "smooth")
    assert "stopped heartbeating" in failed.error_message


def test_a_worker_that_lost_its_job_cannot_update_it(catalog: Session, job_settings: Settings):
    [job_id] = submit_jobs(catalog, 1)
    assert queue.claim(catalog, "old:1:a", job_settings.jobs).id == job_id
    _make_stale(catalog, job_id, worker_id="old:1:a")
    assert queue.claim(catalog, "new:2:b", job_settings.jobs).id == job_id
    assert not queue.beat(catalog, job_id, "old:1:a", progress=0.5)
    assert not queue.finish(catalog, job_id, "old:1:a", "succeeded")
    assert not queue.check(catalog, job_id, "old:1:a").owned
    assert queue.finish(catalog, job_id, "new:2:b", "succeeded")
    assert np.isclose(job_row(job_settings, job_id).progress, 1.0)
