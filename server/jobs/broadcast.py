"""One reader of job changes for every event stream of the process.

``GET /api/jobs/{id}/events`` streams do not read the database themselves, nor hold a
connection while they wait: each subscribes to ``JobChanges``, whose single task reads the
jobs being watched, all of them in one query on a connection of its own (never one of the
request pool), and wakes the streams whose job changed. It reads every ``POLL_S`` while a
stream is open; on PostgreSQL it also LISTENs on ``CHANNEL``, which the job queue NOTIFYs
at every change of a job (``server.jobs.queue``), so a change is read at once and the
reads between changes fall back to every ``LISTEN_POLL_S``.

A stream sees every state its job passes through that a read catches (the worker writes
progress at most every 0.2 s; a read every 0.25 s catches nearly every step), the last one
always.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import anyio
from sqlalchemy import select
from sqlalchemy.exc import SQLAlchemyError

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Job
from server.jobs.schemas import JobOut
from server.jobs.wakeup import CHANGES_CHANNEL, listen

log = logging.getLogger(__name__)

POLL_S = 0.25
LISTEN_POLL_S = 2.0
ERROR_BACKOFF_S = 2.0
GONE = None
"""What a watch gives for a job that does not exist (never did, or was deleted)."""


class Timeout:
    """What ``Watch.next`` gives when nothing changed in time."""


TIMEOUT = Timeout()


@dataclass
class _Watched:
    """One watched job: its latest read (``version`` 0: not read yet), the watchers."""

    version: int = 0
    job: dict[str, Any] | None = None
    watchers: int = 0
    changed: asyncio.Event = field(default_factory=asyncio.Event)


class Watch:
    """A stream's subscription to one job (``JobChanges.watch``); close it when done."""

    def __init__(self, changes: JobChanges, job_id: str) -> None:
        self.changes, self.job_id, self.seen, self.closed = changes, job_id, 0, False

    async def next(self, timeout: float) -> dict[str, Any] | None | Timeout:
        """The job (a ``JobOut`` dict, or GONE) once a read newer than the last one given
        is in, or TIMEOUT after ``timeout`` seconds."""
        watched = self.changes._watched[self.job_id]
        if watched.version <= self.seen:
            event = watched.changed
            try:
                await asyncio.wait_for(event.wait(), timeout)
            except TimeoutError:
                return TIMEOUT
        if watched.version <= self.seen:
            return TIMEOUT
        self.seen = watched.version
        return watched.job

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.changes._unwatch(self.job_id)


class JobChanges:
    """The process's reader of watched jobs (``run`` is its task)."""

    def __init__(self, database_url: str) -> None:
        self.database_url = database_url
        self._engine = make_engine(database_url, pool_size=1, pool_timeout_s=30)
        self._sessions = make_sessionmaker(self._engine)
        self._limiter = anyio.CapacityLimiter(1)
        self._watched: dict[str, _Watched] = {}
        self._wake = asyncio.Event()
        self._stop = threading.Event()
        self._listening = False
        self.reads = 0

    def watch(self, job_id: str) -> Watch:
        """Subscribe to ``job_id``; the reader reads it at once."""
        watched = self._watched.setdefault(job_id, _Watched())
        watched.watchers += 1
        self._wake.set()
        return Watch(self, job_id)

    @property
    def watched(self) -> int:
        """Jobs watched now."""
        return len(self._watched)

    def _unwatch(self, job_id: str) -> None:
        watched = self._watched.get(job_id)
        if watched is not None:
            watched.watchers -= 1
            if watched.watchers <= 0:
                del self._watched[job_id]

    async def run(self) -> None:
        """Read the watched jobs until cancelled (the application's lifespan task)."""
        loop = asyncio.get_running_loop()
        self._wake, self._stop = asyncio.Event(), threading.Event()  # this loop's
        for watched in self._watched.values():
            watched.changed = asyncio.Event()
        if self._watched:
            self._wake.set()
        if self._engine.dialect.name == "postgresql":
            self._listening = True
            threading.Thread(
                target=listen,
                name="ohrc-job-changes",
                daemon=True,
                kwargs={
                    "database_url": self.database_url,
                    "stop": self._stop,
                    "wake": lambda: loop.call_soon_threadsafe(self._wake.set),
                    "channel": CHANGES_CHANNEL,
                },
            ).start()
        try:
            while True:
                if self._watched:
                    period = LISTEN_POLL_S if self._listening else POLL_S
                    try:
                        await asyncio.wait_for(self._wake.wait(), period)
                    except TimeoutError:
                        pass
                else:
                    await self._wake.wait()
                self._wake.clear()
                ids = list(self._watched)
                if not ids:
                    continue
                try:
                    jobs = await anyio.to_thread.run_sync(self._read, ids, limiter=self._limiter)
                except SQLAlchemyError as exc:
                    log.warning("cannot read the watched jobs: %s", exc)
                    await asyncio.sleep(ERROR_BACKOFF_S)
                    continue
                self._publish(ids, jobs)
        finally:
            self._stop.set()

    def _read(self, ids: list[str]) -> dict[str, dict[str, Any]]:
        """The watched jobs that exist, as JobOut dicts, in one query."""
        self.reads += 1
        with self._sessions() as session:
            rows = session.scalars(select(Job).where(Job.id.in_(ids))).all()
            return {row.id: JobOut.model_validate(row).model_dump(mode="json") for row in rows}

    def _publish(self, ids: Iterable[str], jobs: dict[str, dict[str, Any]]) -> None:
        for job_id in ids:
            watched = self._watched.get(job_id)
            if watched is None:
                continue
            job = jobs.get(job_id, GONE)
            if watched.version and job == watched.job:
                continue
            watched.job, watched.version = job, watched.version + 1
            watched.changed.set()
            watched.changed = asyncio.Event()

    def close(self) -> None:
        """Stop listening and release the connection."""
        self._stop.set()
        self._engine.dispose()
