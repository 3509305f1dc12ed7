"""Supervision of one running job by its worker: start the job process, forward its
progress to the database with the heartbeat, stop it when the job is cancelled or the
worker shuts down, and record the outcome.

Progress is written at most every ``PROGRESS_INTERVAL_S`` (and at every stage change); the
worker writes the heartbeat of all its jobs. Ownership and cancellation are checked every
``TICK_S``. A job process that has not stopped ``cancel_grace_s`` after being asked to is
killed; so is one whose job another worker took over.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from server.core.file_access import FileRefused, check_job_files
from server.core.models import Job, utc_now
from server.core.settings import JobSettings
from server.jobs import queue
from server.jobs.files import DiskSpaceError, append_log, check_free_space
from server.jobs.pipelines import JobPipeline, Runner, pipeline_of
from server.jobs.runner import child_main, process_context

PROGRESS_INTERVAL_S = 0.2
TICK_S = 0.25


@dataclass
class Progress:
    """The latest progress a job process reported."""

    stage: str | None = None
    overall: float = 0.0
    stages: dict[str, float] = field(default_factory=dict)
    stage_started_at: datetime | None = None
    changed: bool = False
    stage_changed: bool = False

    def update(self, stage: str, fraction: float, overall: float) -> None:
        if stage != self.stage:
            self.stage, self.stage_started_at, self.stage_changed = stage, utc_now(), True
        self.stages[stage] = round(float(fraction), 4)
        self.overall, self.changed = round(float(overall), 4), True

    def values(self) -> dict[str, Any]:
        """Column values of the job row, and mark them written."""
        self.changed = self.stage_changed = False
        return {
            "stage": self.stage,
            "progress": self.overall,
            "stage_progress": dict(self.stages),
            "stage_started_at": self.stage_started_at,
        }


class JobProcess:
    """A job's child process and the pipe it reports through."""

    def __init__(
        self, module: str, run: Runner, job: Job, job_dir: Path, dask_address: str | None, nice: int
    ) -> None:
        """Start ``run`` on the job in a process of the fork server preloading ``module``."""
        context = process_context(module)
        self.messages, sender = context.Pipe(duplex=False)
        self.cancel = context.Event()
        self.process = context.Process(
            target=child_main,
            name=f"ohrc-job-{job.id}",
            args=(
                run,
                job.spec,
                str(job_dir),
                job.selection,
                sender,
                self.cancel,
                dask_address,
                nice,
            ),
        )
        self.process.start()
        sender.close()
        self.outcome: tuple[str, str | None, str | None] | None = None
        self.ended = False  # the pipe is closed: nothing more will come

    def receive(self, progress: Progress, timeout: float) -> None:
        """Read the messages that arrive within ``timeout`` seconds."""
        try:
            while self.outcome is None:
                alive = self.process.is_alive()  # before polling: then no message is lost
                if not self.messages.poll(timeout):
                    self.ended = not alive
                    return
                kind, *payload = self.messages.recv()
                if kind == "progress":
                    progress.update(*payload)
                else:
                    self.outcome = tuple(payload)
                timeout = 0
        except (EOFError, OSError):  # the process ended; an outcome was sent or not
            self.ended = True

    @property
    def running(self) -> bool:
        """Whether the process may still report: no outcome yet and the pipe still open
        (messages may wait in the pipe after the process has exited)."""
        return self.outcome is None and not self.ended

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()

    def close(self) -> None:
        self.kill()
        self.process.join()
        self.messages.close()
        self.process.close()


@dataclass
class Supervision:
    """One worker's supervision of one job (built by the worker; ``run`` blocks)."""

    sessions: sessionmaker[Session]
    settings: JobSettings
    worker_id: str
    job: Job
    job_dir: Path
    stopping: threading.Event  # the worker is shutting down
    min_free_bytes: int = 0  # disk that must stay free beyond the job's need (bytes)
    roots: tuple[Path, ...] | None = None  # where its input files must lie (None: unchecked)
    stop_reason: str | None = None  # "cancelled", "shutdown" or "lost"
    stop_time: float = 0.0

    def run(self, pipeline: JobPipeline, dask_address: str | None) -> str:
        """Run the job to its end; return what became of it (a state, or "lost"). A job
        whose file system lacks the disk it needs, or one of whose input files now leads
        outside the roots (``server.core.file_access``: a link swapped in since submission),
        fails before its first stage."""
        attempt = f" (attempt {self.job.attempts})" if self.job.attempts > 1 else ""
        append_log(self.job_dir, f"worker {self.worker_id} started the job{attempt}")
        own = pipeline_of(self.job.spec, pipeline)  # the job kind's (a mosaic's) or the worker's
        try:
            check_free_space(self.job_dir, own.disk_bytes(self.job.spec), self.min_free_bytes)
        except DiskSpaceError as exc:
            return self._record(queue.FAILED, None, str(exc))
        if self.roots is not None:
            try:
                check_job_files(self.job.spec, self.roots)
            except FileRefused as exc:
                return self._record(queue.FAILED, None, f"input refused: {exc}")
        child = JobProcess(
            pipeline.module, own.run, self.job, self.job_dir, dask_address, self.settings.job_nice
        )
        progress = Progress()
        try:
            self._watch(child, progress)
            child.process.join()
            return self._conclude(child, progress)
        finally:
            child.close()

    def _watch(self, child: JobProcess, progress: Progress) -> None:
        last_write = 0.0
        while child.running:
            child.receive(progress, TICK_S)
            now = time.monotonic()
            self._check_stop(child, now)
            if self.stop_reason == "lost":
                return
            if progress.stage_changed or (
                progress.changed and now - last_write >= PROGRESS_INTERVAL_S
            ):
                with self.sessions() as session:
                    queue.beat(session, self.job.id, self.worker_id, **progress.values())
                last_write = now

    def _check_stop(self, child: JobProcess, now: float) -> None:
        """Ask the job process to stop when needed; kill it when it does not."""
        if self.stop_reason is None:
            with self.sessions() as session:
                status = queue.check(session, self.job.id, self.worker_id)
            if not status.owned:
                self.stop_reason = "lost"
                child.kill()
            elif status.cancel_requested or self.stopping.is_set():
                self.stop_reason = "cancelled" if status.cancel_requested else "shutdown"
                self.stop_time = now
                child.cancel.set()
        elif now - self.stop_time > self.settings.cancel_grace_s and child.running:
            append_log(
                self.job_dir,
                f"the job process did not stop within {self.settings.cancel_grace_s:g} s: killed",
                "WARNING",
            )
            child.kill()

    def _conclude(self, child: JobProcess, progress: Progress) -> str:
        """Record the outcome in the job row and the log; return the final state."""
        state, stage, message = child.outcome or (None, progress.stage, None)
        if self.stop_reason is None and self.stopping.is_set():
            self.stop_reason = "shutdown"  # the process ended before it was asked to stop
        if self.stop_reason == "lost":
            append_log(
                self.job_dir,
                f"worker {self.worker_id}: another worker took the job "
                "over (this worker's heartbeat was late); stopped here",
                "WARNING",
            )
            return "lost"
        if progress.changed:
            with self.sessions() as session:
                queue.beat(session, self.job.id, self.worker_id, **progress.values())
        if self.stop_reason == "shutdown" and state != "succeeded":
            with self.sessions() as session:
                queue.release(session, self.job.id, self.worker_id)
            append_log(
                self.job_dir, f"worker {self.worker_id} is shutting down: job returned to the queue"
            )
            return queue.QUEUED
        if self.stop_reason == "cancelled" and state != "succeeded":
            state, stage, message = queue.CANCELLED, None, "cancelled at the user's request"
        elif state is None:
            state, message = queue.FAILED, _died(child.process.exitcode)
        return self._record(state, stage, message)

    def _record(self, state: str, stage: str | None, message: str | None) -> str:
        """Write the job's final state to its row and its log; return the state."""
        with self.sessions() as session:
            queue.finish(session, self.job.id, self.worker_id, state, stage, message)
        append_log(
            self.job_dir,
            f"job {state}" + (f": {message}" if message else ""),
            "ERROR" if state == queue.FAILED else "INFO",
        )
        return state


def _died(exitcode: int | None) -> str:
    """Why a job process ended without reporting an outcome."""
    if exitcode is not None and exitcode < 0:
        return (
            f"the job process was killed by signal {-exitcode} (out of memory?): read "
            "the log, then retry"
        )
    return f"the job process ended with exit code {exitcode} before finishing: read the log"
