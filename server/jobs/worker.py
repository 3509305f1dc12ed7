"""Workers: claim queued jobs and run each under supervision, up to a concurrency limit.

``ohrc worker`` runs one in the foreground until SIGTERM or SIGINT; ``ohrc serve`` and
``ohrc demo`` run one in a background thread (``embedded_worker``), which the API wakes when
a job is submitted (``server.jobs.wakeup`` wakes workers elsewhere). A heartbeat thread
keeps the worker's running jobs marked alive. On shutdown a worker stops claiming, asks its
job processes to stop, and puts their jobs back in the queue, where they resume from their
finished stages.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

from sqlalchemy.exc import SQLAlchemyError

from server.core.db import make_engine, make_sessionmaker
from server.core.settings import Settings
from server.jobs import queue
from server.jobs.dask_client import close_client, dashboard_link, get_client, scheduler_address
from server.jobs.files import job_folder
from server.jobs.pipelines import JobPipeline, default_pipeline
from server.jobs.runner import start_job_server
from server.jobs.supervisor import Supervision
from server.jobs.wakeup import listen

if TYPE_CHECKING:
    from distributed import Client

log = logging.getLogger(__name__)


class Worker:
    """A job worker over the settings' database and data directory."""

    def __init__(self, settings: Settings, pipeline: JobPipeline | None = None) -> None:
        self.settings = settings
        self.pipeline = pipeline or default_pipeline()
        self.id = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"
        self.stopping = threading.Event()
        self._wake = threading.Event()
        self._done = threading.Event()  # every job has stopped: no more heartbeats
        self._engine = make_engine(settings.database_url)
        self._sessions = make_sessionmaker(self._engine)
        self._threads: dict[str, threading.Thread] = {}
        self._client: Client | None = None

    def wake(self) -> None:
        """Look for queued jobs now rather than at the next poll."""
        self._wake.set()

    def stop(self) -> None:
        """Ask the worker to stop (safe from a signal handler); ``run`` then returns."""
        self.stopping.set()
        self._wake.set()

    def run(self) -> None:
        """Claim and run jobs until ``stop``; then wait until the running jobs have stopped."""
        self._client = get_client(self.settings.jobs)
        start_job_server(self.pipeline)
        heartbeat = threading.Thread(target=self._beat, name="ohrc-heartbeat", daemon=True)
        heartbeat.start()
        threading.Thread(
            target=listen,
            args=(self.settings.database_url, self.wake, self._done),
            name="ohrc-listen",
            daemon=True,
        ).start()
        log.info(
            "worker %s: running up to %d jobs at once", self.id, self.settings.jobs.concurrency
        )
        try:
            while not self.stopping.is_set():
                self._wake.clear()
                self._reap()
                if len(self._threads) < self.settings.jobs.concurrency and self._claim():
                    continue
                self._wake.wait(self.settings.jobs.poll_s)
            for thread in list(self._threads.values()):
                thread.join()
        finally:
            self._done.set()
            heartbeat.join()
            close_client(self._client)
            self._engine.dispose()
        log.info("worker %s: stopped", self.id)

    def _beat(self) -> None:
        """Write the heartbeat of the worker's running jobs until the worker has stopped."""
        while not self._done.wait(self.settings.jobs.heartbeat_s):
            try:
                with self._sessions() as session:
                    queue.beat_all(session, self.id)
            except SQLAlchemyError as exc:
                log.warning("worker %s: cannot write the heartbeat: %s", self.id, exc)

    def _reap(self) -> None:
        for job_id, thread in list(self._threads.items()):
            if not thread.is_alive():
                del self._threads[job_id]

    def _claim(self) -> bool:
        """Claim one job and start supervising it; False when none is queued."""
        try:
            with self._sessions() as session:
                if not queue.has_work(session, self.settings.jobs):
                    return False
                job = queue.claim(
                    session, self.id, self.settings.jobs, dashboard_link(self._client)
                )
        except SQLAlchemyError as exc:
            log.warning("worker %s: cannot reach the job queue: %s", self.id, exc)
            return False
        if job is None:
            return False
        log.info("worker %s: claimed job %s", self.id, job.id)
        supervision = Supervision(
            self._sessions,
            self.settings.jobs,
            self.id,
            job,
            job_folder(self.settings.data_dir, job.id),
            self.stopping,
            self.settings.min_free_bytes,
            self.settings.allowed_roots,
        )
        thread = threading.Thread(
            target=self._supervise, args=(supervision,), name=f"ohrc-job-{job.id}", daemon=True
        )
        self._threads[job.id] = thread
        thread.start()
        return True

    def _supervise(self, supervision: Supervision) -> None:
        try:
            state = supervision.run(self.pipeline, scheduler_address(self._client))
            log.info("worker %s: job %s %s", self.id, supervision.job.id, state)
        except Exception:  # the job's heartbeat stops: another claim requeues it
            log.exception("worker %s: supervising job %s failed", self.id, supervision.job.id)
        finally:
            self._wake.set()


@contextmanager
def embedded_worker(settings: Settings, pipeline: JobPipeline | None = None) -> Iterator[Worker]:
    """A worker running in a background thread for the duration of the block."""
    worker = Worker(settings, pipeline)
    thread = threading.Thread(target=worker.run, name="ohrc-worker", daemon=True)
    thread.start()
    try:
        yield worker
    finally:
        worker.stop()
        thread.join()


@contextmanager
def app_worker(app, enabled: bool) -> Iterator[Worker | None]:
    """The application's embedded worker for the block (None when not ``enabled``), run
    with ``app.state.job_pipeline`` when set; the job API wakes it on each submission."""
    if not enabled:
        app.state.job_worker = None
        yield None
        return
    pipeline = getattr(app.state, "job_pipeline", None)
    with embedded_worker(app.state.settings, pipeline) as worker:
        app.state.job_worker = worker
        try:
            yield worker
        finally:
            app.state.job_worker = None
