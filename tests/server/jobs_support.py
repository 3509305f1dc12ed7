"""Support of the job tests: both databases, the tiny archive catalogued, submitting and
waiting for jobs, worker processes running the test pipeline (``jobs_pipeline``)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, make_url, select, text
from sqlalchemy.orm import Session

from pipeline.synthetic import presets
from pipeline.synthetic.archive import build_archive
from server.catalog.ingest import ingest_paths
from server.core.db import make_engine, make_sessionmaker, upgrade_to_head
from server.core.models import Job, Product
from server.core.settings import Settings, sqlite_url
from server.jobs import queue

POSTGRES_ENV = "OHRC_TEST_POSTGRES_URL"
QUICK_ENV = {
    "OHRC_JOB_HEARTBEAT_S": "0.3",
    "OHRC_JOB_STALE_S": "3",
    "OHRC_JOB_CANCEL_GRACE_S": "1",
    "OHRC_DASK_WORKERS": "0",
}
"""Worker settings that make heartbeats and stale detection quick in tests, without Dask."""
WINDOW = [0, 0, 256, 320]
HERE = Path(__file__).resolve().parent
"""This folder: pytest puts it on sys.path, so the test modules import these helpers as
top-level modules (``jobs_support``, ``jobs_pipeline``); worker processes get it too."""
REPO_ROOT = HERE.parents[1]


@pytest.fixture(scope="session")
def tiny_archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny synthetic archive (three images with cameras, a NAC DTM), built once."""
    out = tmp_path_factory.mktemp("tiny")
    build_archive(presets.tiny(), out)
    return out / "archive"


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """An empty database: an SQLite file, or a new PostgreSQL database on the server of
    $OHRC_TEST_POSTGRES_URL (skipped when unset), dropped afterwards."""
    if request.param == "sqlite":
        yield sqlite_url(tmp_path / "catalog.sqlite")
        return
    admin_url = os.environ.get(POSTGRES_ENV)
    if not admin_url:
        pytest.skip(f"{POSTGRES_ENV} is not set (make test sets it: scripts/postgres-test.sh)")
    name = f"ohrc_test_{uuid.uuid4().hex[:12]}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as connection:
        connection.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield make_url(admin_url).set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as connection:
            connection.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


@pytest.fixture
def job_settings(tmp_path: Path, database_url: str, tiny_archive: Path) -> Settings:
    """Settings on the database, with quick heartbeats and no Dask; the tiny archive is
    their archive root (jobs read files only inside the roots: ``server.core.file_access``)."""
    data_dir = tmp_path / "data"
    data_dir.mkdir()
    return Settings.from_env(
        {**QUICK_ENV, "DATABASE_URL": database_url, "OHRC_ARCHIVE_ROOTS": str(tiny_archive)},
        data_dir=data_dir,
    )


@pytest.fixture
def catalog(job_settings: Settings, tiny_archive: Path) -> Iterator[Session]:
    """A session on the migrated database holding the tiny archive."""
    upgrade_to_head(job_settings.database_url)
    engine = make_engine(job_settings.database_url)
    with make_sessionmaker(engine)() as session:
        report = ingest_paths(session, [tiny_archive], [tiny_archive])
        assert not report.errors, report.errors
        yield session
    engine.dispose()


def product_ids(session: Session) -> list[str]:
    """The catalogued products by acquisition time."""
    return list(
        session.scalars(
            Product.__table__.select().with_only_columns(Product.id).order_by(Product.start_utc)
        )
    )


def submit_jobs(session: Session, count: int, **parameters: Any) -> list[str]:
    """Queue ``count`` jobs of the test pipeline over the first pair; their ids."""
    left, right = (session.get(Product, pid) for pid in product_ids(session)[:2])
    spec = {"left": left.label_path, "right": right.label_path, "left_window": WINDOW, **parameters}
    return [queue.submit(session, spec, left.id, right.id).id for _ in range(count)]


def wait_for(condition: Callable[[], Any], timeout: float, what: str) -> Any:
    """Poll ``condition`` until it returns a true value; fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def api_state(api: TestClient, job_id: str, states: tuple[str, ...], timeout: float = 30) -> dict:
    """The job detail from the API once the job is in one of ``states``."""

    def reached() -> dict | None:
        job = api.get(f"/api/jobs/{job_id}").json()
        return job if job["state"] in states else None

    return wait_for(reached, timeout, f"job {job_id} to reach {', '.join(states)}")


def job_states(settings: Settings, ids: list[str]) -> list[str]:
    """The states of the jobs, read in one query (a consistent snapshot)."""
    engine = make_engine(settings.database_url)
    try:
        with engine.connect() as connection:
            states = dict(
                connection.execute(select(Job.id, Job.state).where(Job.id.in_(ids))).all()
            )
        return [states[job_id] for job_id in ids]
    finally:
        engine.dispose()


def job_row(settings: Settings, job_id: str) -> Job:
    """A fresh read of the job's row."""
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            return session.get(Job, job_id)
    finally:
        engine.dispose()


# Worker processes ------------------------------------------------------------------------


def start_worker(
    settings: Settings, concurrency: int = 1, extra_env: dict[str, str] | None = None
) -> subprocess.Popen:
    """A worker process running the test pipeline on the settings' database; its standard
    error goes to ``worker-<pid>.log`` in the data directory."""
    path = os.pathsep.join(filter(None, [str(HERE), str(REPO_ROOT), os.environ.get("PYTHONPATH")]))
    env = {
        **os.environ,
        **QUICK_ENV,
        "DATABASE_URL": settings.database_url,
        "OHRC_ARCHIVE_ROOTS": os.pathsep.join(map(str, settings.archive_roots)),
        "PYTHONPATH": path,
        **(extra_env or {}),
    }
    log = (settings.data_dir / f"worker-{uuid.uuid4().hex[:8]}.log").open("w")
    with log:
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "jobs_pipeline",
                "--data-dir",
                str(settings.data_dir),
                "--concurrency",
                str(concurrency),
            ],
            cwd=REPO_ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=log,
        )
    process.log_path = Path(log.name)
    return process


def stop_worker(process: subprocess.Popen, timeout: float = 20) -> str:
    """SIGTERM the worker, wait for it to exit; its standard error."""
    if process.poll() is None:
        process.terminate()
    try:
        process.wait(timeout)
    except subprocess.TimeoutExpired as exc:
        process.kill()
        process.wait()
        raise AssertionError(
            f"worker did not stop within {timeout} s after SIGTERM: {process.log_path.read_text()}"
        ) from exc
    return process.log_path.read_text()
