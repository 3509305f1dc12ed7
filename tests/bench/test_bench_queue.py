"""Benchmark: queue overhead, from submitting a job to a worker running it, with an idle
worker (each job is submitted once the previous one has finished).

Measured from the job row's own timestamps (``created_at`` at submission, ``started_at``
at the claim) for the worker embedded in the application (woken by the API) and for a
separate worker process (woken by NOTIFY on PostgreSQL; polling every
``OHRC_WORKER_POLL_S``, 0.05 s by default, on SQLite). Run with `make bench`.
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "server"))

from jobs_pipeline import TEST_PIPELINE  # noqa: E402
from jobs_support import (  # noqa: E402, F401 (fixtures)
    WINDOW,
    catalog,
    database_url,
    job_row,
    job_settings,
    product_ids,
    start_worker,
    stop_worker,
    submit_jobs,
    tiny_archive,
    wait_for,
)
from server.api.app import create_app  # noqa: E402
from server.core.settings import Settings  # noqa: E402

JOBS = 20
LIMIT_MS = 50.0


def _latency_ms(settings: Settings, job_id: str) -> float:
    job = wait_for(
        lambda: (lambda j: j.state == "succeeded" and j)(job_row(settings, job_id)),
        30,
        f"job {job_id}",
    )
    return (job.started_at - job.created_at).total_seconds() * 1000


def _report(name: str, latencies: list[float]) -> float:
    median = statistics.median(latencies)
    print(
        f"\nqueue overhead, {name}: median {median:.1f} ms, max {max(latencies):.1f} ms "
        f"over {len(latencies)} jobs (submit to running, idle worker)"
    )
    return median


def test_submit_to_running_with_the_embedded_worker(
    job_settings: Settings, catalog: Session, database_url: str
):
    app = create_app(job_settings, worker=True)
    app.state.job_pipeline = TEST_PIPELINE
    left, right = product_ids(catalog)[:2]
    latencies = []
    with TestClient(app) as api:
        for _ in range(JOBS):
            answer = api.post(
                "/api/jobs", json={"left": left, "right": right, "left_window": WINDOW}
            )
            latencies.append(_latency_ms(job_settings, answer.json()["id"]))
    backend = database_url.split(":")[0]
    assert _report(f"embedded worker, {backend}", latencies) <= LIMIT_MS


def test_submit_to_running_with_a_worker_process(
    job_settings: Settings, catalog: Session, database_url: str
):
    worker = start_worker(job_settings)
    try:
        _latency_ms(job_settings, submit_jobs(catalog, 1)[0])  # waits for the worker to start
        latencies = [_latency_ms(job_settings, submit_jobs(catalog, 1)[0]) for _ in range(JOBS)]
    finally:
        stop_worker(worker)
    backend = database_url.split(":")[0]
    assert _report(f"worker process, {backend}", latencies) <= LIMIT_MS
