"""Job state transitions, each one transaction whose conditions make it safe under races.

A worker claims the oldest queued job atomically: on SQLite inside ``BEGIN IMMEDIATE`` (one
writer at a time, so two workers never see the same queued row), on PostgreSQL with
``SELECT ... FOR UPDATE SKIP LOCKED`` (concurrent claimers skip each other's rows). The
same transaction first returns to the queue the running jobs whose heartbeat is older than
the stale timeout. Every update by a worker is conditional on the job still being its own
and running, so a worker that was presumed dead cannot overwrite its successor's state.
On PostgreSQL every change NOTIFYs the API's event streams (``wakeup.notify_change``).
"""

from __future__ import annotations

import shutil
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any, cast

from sqlalchemy import CursorResult, Executable, and_, delete, func, or_, select, update
from sqlalchemy.orm import Session

from server.core.models import JOB_STATES, Job, utc_now
from server.core.settings import JobSettings
from server.jobs.files import folder_bytes, job_folder, set_aside
from server.jobs.wakeup import notify, notify_change

QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELLED = JOB_STATES
FINISHED = (SUCCEEDED, FAILED, CANCELLED)
REMOVABLE = (QUEUED, *FINISHED)
"""States in which a job may be deleted: any but running."""


class JobStateError(Exception):
    """The job is in a state that does not allow the requested action."""


class JobNotFound(LookupError):
    """No job has that id."""


@dataclass(frozen=True)
class Removed:
    """A job deleted with its folder: its id, last state, end time and the bytes freed."""

    id: str
    state: str
    finished_at: datetime | None
    bytes: int


@dataclass(frozen=True)
class Ownership:
    """What a worker learns about one of its jobs: whether it still holds it, and whether
    the user asked to cancel it."""

    owned: bool
    cancel_requested: bool


def submit(
    session: Session,
    spec: dict[str, Any],
    left_id: str | None,
    right_id: str | None,
    pair_id: int | None = None,
    selection: str | None = None,
) -> Job:
    """Insert a queued job for a validated spec and commit."""
    job = Job(
        id=uuid.uuid4().hex,
        state=QUEUED,
        left_id=left_id,
        right_id=right_id,
        pair_id=pair_id,
        spec=spec,
        selection=selection,
        progress=0.0,
        stage_progress={},
        attempts=0,
        cancel_requested=False,
        created_at=utc_now(),
    )
    session.add(job)
    notify(session)
    session.commit()
    return job


@contextmanager
def _write_transaction(session: Session) -> Iterator[None]:
    """A transaction holding SQLite's write lock from its start (no-op elsewhere)."""
    if session.get_bind().dialect.name == "sqlite":
        session.connection().exec_driver_sql("BEGIN IMMEDIATE")
    try:
        yield
        session.commit()
    except BaseException:
        session.rollback()
        raise


def has_work(session: Session, settings: JobSettings) -> bool:
    """Whether a job is queued or stale, read without taking a lock (for idle polling)."""
    stale = utc_now() - timedelta(seconds=settings.stale_s)
    found = session.scalar(
        select(Job.id)
        .where(or_(Job.state == QUEUED, and_(Job.state == RUNNING, Job.heartbeat_at < stale)))
        .limit(1)
    )
    session.commit()
    return found is not None


def claim(
    session: Session, worker_id: str, settings: JobSettings, dashboard: str | None = None
) -> Job | None:
    """Requeue stale jobs, then take the oldest queued job for ``worker_id``; None if none."""
    now = utc_now()
    with _write_transaction(session):
        _requeue_stale(session, settings, now)
        job = session.scalars(
            select(Job)
            .where(Job.state == QUEUED)
            .order_by(Job.created_at, Job.id)
            .limit(1)
            .with_for_update(skip_locked=True)
        ).first()
        if job is not None:
            job.state, job.worker_id, job.attempts = RUNNING, worker_id, job.attempts + 1
            job.started_at = job.heartbeat_at = now
            job.dask_dashboard = dashboard
        notify_change(session)
    return job


def _requeue_stale(session: Session, settings: JobSettings, now) -> None:
    """Jobs whose worker stopped heartbeating: cancelled if so asked, failed after
    ``max_attempts`` claims, otherwise queued again (they resume from finished stages)."""
    stale = update(Job).where(
        Job.state == RUNNING, Job.heartbeat_at < now - timedelta(seconds=settings.stale_s)
    )
    lost = {"worker_id": None, "finished_at": now}
    session.execute(stale.where(Job.cancel_requested).values(state=CANCELLED, **lost))
    session.execute(
        stale.where(Job.attempts >= settings.max_attempts).values(
            state=FAILED,
            error_stage=Job.stage,
            **lost,
            error_message=(
                f"its worker stopped heartbeating during each of {settings.max_attempts} attempts "
                "(killed, or out of memory?): read the log, then retry"
            ),
        )
    )
    session.execute(stale.values(state=QUEUED, worker_id=None))


def check(session: Session, job_id: str, worker_id: str) -> Ownership:
    """Whether ``worker_id`` still runs ``job_id``, and whether cancellation was asked."""
    row = session.execute(
        select(Job.state, Job.worker_id, Job.cancel_requested).where(Job.id == job_id)
    ).first()
    session.commit()
    owned = row is not None and row.state == RUNNING and row.worker_id == worker_id
    return Ownership(owned, bool(row and row.cancel_requested))


def beat(session: Session, job_id: str, worker_id: str, **values: Any) -> bool:
    """Write progress ``values`` and the heartbeat; False when the job is no longer ours."""
    return _update_own(session, job_id, worker_id, heartbeat_at=utc_now(), **values)


def beat_all(session: Session, worker_id: str) -> None:
    """Write the heartbeat of every job ``worker_id`` runs."""
    session.execute(
        update(Job)
        .where(Job.worker_id == worker_id, Job.state == RUNNING)
        .values(heartbeat_at=utc_now())
    )
    notify_change(session)
    session.commit()


def finish(
    session: Session,
    job_id: str,
    worker_id: str,
    state: str,
    error_stage: str | None = None,
    error_message: str | None = None,
) -> bool:
    """Record the outcome of a job the worker still holds; False if it no longer does."""
    if state not in FINISHED:
        raise ValueError(f"{state!r} is not a final state ({', '.join(FINISHED)})")
    extra = {"progress": 1.0} if state == SUCCEEDED else {}
    return _update_own(
        session,
        job_id,
        worker_id,
        state=state,
        error_stage=error_stage,
        error_message=error_message,
        finished_at=utc_now(),
        **extra,
    )


def release(session: Session, job_id: str, worker_id: str) -> bool:
    """Put a job the worker holds back in the queue (the worker is shutting down)."""
    return _update_own(session, job_id, worker_id, state=QUEUED, worker_id=None)


def _dml(session: Session, statement: Executable) -> CursorResult[Any]:
    """``session.execute`` of an UPDATE or DELETE, whose result is a CursorResult (with its
    ``rowcount``; SQLAlchemy types every result as a plain Result)."""
    return cast(CursorResult[Any], session.execute(statement))


def _update_own(session: Session, job_id: str, owner: str, **values: Any) -> bool:
    result = _dml(
        session,
        update(Job)
        .where(Job.id == job_id, Job.worker_id == owner, Job.state == RUNNING)
        .values(**values),
    )
    notify_change(session)
    session.commit()
    return result.rowcount == 1


def cancel(session: Session, job_id: str) -> Job:
    """Cancel a queued job at once; ask the worker of a running one to stop."""
    now = utc_now()
    if not _update_if(session, job_id, (QUEUED,), state=CANCELLED, finished_at=now):
        if not _update_if(session, job_id, (RUNNING,), cancel_requested=True):
            raise JobStateError(
                f"job {job_id} has {_state(session, job_id)}: only queued "
                "or running jobs can be cancelled"
            )
    return _fresh(session, job_id)


def retry(session: Session, job_id: str) -> Job:
    """Queue a failed or cancelled job again; it resumes from its finished stages."""
    if not _update_if(
        session,
        job_id,
        (FAILED, CANCELLED),
        state=QUEUED,
        worker_id=None,
        cancel_requested=False,
        error_stage=None,
        error_message=None,
        finished_at=None,
        stage=None,
        progress=0.0,
        stage_progress={},
    ):
        raise JobStateError(
            f"job {job_id} has {_state(session, job_id)}: only failed or "
            "cancelled jobs can be retried"
        )
    notify(session)
    session.commit()
    return _fresh(session, job_id)


def _update_if(session: Session, job_id: str, states: tuple[str, ...], **values: Any) -> bool:
    result = _dml(
        session, update(Job).where(Job.id == job_id, Job.state.in_(states)).values(**values)
    )
    notify_change(session)
    session.commit()
    return result.rowcount == 1


def _state(session: Session, job_id: str) -> str:
    state = session.scalar(select(Job.state).where(Job.id == job_id))
    return f"state {state}" if state else "been deleted"


def _fresh(session: Session, job_id: str) -> Job:
    job = session.get(Job, job_id, populate_existing=True)
    assert job is not None
    return job


def remove(
    session: Session, job_id: str, data_dir: Path, states: Sequence[str] = REMOVABLE
) -> Removed:
    """Delete a job in one of ``states`` (never a running one) with its folder, together.

    The row is deleted (which locks it against a claim), the folder renamed aside, then
    the deletion committed and the folder's files removed: should the commit fail, the
    folder is put back. Raises JobNotFound, or JobStateError naming the job's state.
    """
    job = session.get(Job, job_id, populate_existing=True)
    if job is None:
        raise JobNotFound(f"no job {job_id!r}: list jobs with GET /api/jobs")
    folder = job_folder(data_dir, job_id)
    record = Removed(job.id, job.state, job.finished_at, folder_bytes(folder))
    result = _dml(
        session,
        delete(Job)
        .where(Job.id == job_id, Job.state.in_(states))
        .execution_options(synchronize_session=False),
    )
    if result.rowcount != 1:
        session.rollback()
        state = _state(session, job_id)
        hint = " (cancel it first)" if state == f"state {RUNNING}" else ""
        raise JobStateError(
            f"job {job_id} has {state}{hint}: only {', '.join(states)} jobs can be deleted"
        )
    try:
        trash = set_aside(folder)
    except BaseException:
        session.rollback()
        raise
    try:
        notify_change(session)
        session.commit()
    except BaseException:
        session.rollback()
        if trash is not None:
            trash.rename(folder)
        raise
    session.expunge(job)
    if trash is not None:
        shutil.rmtree(trash)
    return record


def finished_before(
    session: Session, cutoff: datetime, states: Sequence[str] = FINISHED
) -> list[Job]:
    """Jobs in one of the finished ``states`` that ended before ``cutoff`` (oldest first;
    a job without an end time counts from its creation)."""
    ended = func.coalesce(Job.finished_at, Job.created_at)
    wanted = [state for state in states if state in FINISHED]
    rows = session.scalars(
        select(Job).where(Job.state.in_(wanted), ended < cutoff).order_by(ended, Job.id)
    ).all()
    session.commit()
    return list(rows)
