"""Job queue and worker settings, read from the environment.

- ``OHRC_JOB_HEARTBEAT_S``: how often a worker writes the heartbeat of its jobs (2 s).
- ``OHRC_JOB_STALE_S``: a running job whose heartbeat is older goes back to the queue (30 s).
- ``OHRC_JOB_CANCEL_GRACE_S``: how long a cancelled job may run on before its process is
  killed (2 s).
- ``OHRC_JOB_MAX_ATTEMPTS``: claims before a job whose workers keep vanishing fails (3).
- ``OHRC_WORKER_CONCURRENCY``: jobs one worker runs at once (1).
- ``OHRC_WORKER_POLL_S``: how often an idle worker looks for queued jobs (0.05 s; a
  read without locks. On PostgreSQL workers are also woken by NOTIFY).
- ``OHRC_JOB_NICE``: the scheduling niceness of job processes and of the local Dask
  workers, 0 to 19 (10: the API, which shares the machine, keeps answering quickly while a
  job takes every core).
- ``OHRC_DASK_SCHEDULER``: address of a Dask scheduler (``tcp://host:8786``); without it
  each worker starts a local cluster.
- ``OHRC_DASK_WORKERS``: Dask worker processes of that local cluster (default: one per
  CPU core; 0 runs tiles serially in the job's process, without Dask).
- ``OHRC_DASK_DASHBOARD``: where the local cluster's dashboard listens (``host:port``;
  default ``127.0.0.1:8787``, loopback only: the dashboard has no access control; a port
  taken makes Dask pick another).
"""
from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass


@dataclass(frozen=True)
class JobSettings:
    """Resolved queue, worker and Dask settings."""

    heartbeat_s: float = 2.0
    stale_s: float = 30.0
    cancel_grace_s: float = 2.0
    max_attempts: int = 3
    concurrency: int = 1
    poll_s: float = 0.05
    job_nice: int = 10
    dask_scheduler: str | None = None
    dask_workers: int | None = None
    dask_dashboard: str = "127.0.0.1:8787"

    @classmethod
    def from_env(cls, env: Mapping[str, str]) -> JobSettings:
        """Settings from ``OHRC_JOB_*``, ``OHRC_WORKER_*`` and ``OHRC_DASK_*`` variables."""
        settings = cls(
            heartbeat_s=_number(env, "OHRC_JOB_HEARTBEAT_S", cls.heartbeat_s),
            stale_s=_number(env, "OHRC_JOB_STALE_S", cls.stale_s),
            cancel_grace_s=_number(env, "OHRC_JOB_CANCEL_GRACE_S", cls.cancel_grace_s),
            max_attempts=int(_number(env, "OHRC_JOB_MAX_ATTEMPTS", cls.max_attempts, whole=True)),
            concurrency=int(_number(env, "OHRC_WORKER_CONCURRENCY", cls.concurrency, whole=True)),
            poll_s=_number(env, "OHRC_WORKER_POLL_S", cls.poll_s),
            job_nice=int(_number(env, "OHRC_JOB_NICE", cls.job_nice, whole=True, zero=True)),
            dask_scheduler=env.get("OHRC_DASK_SCHEDULER") or None,
            dask_workers=(None if not env.get("OHRC_DASK_WORKERS") else
                          int(_number(env, "OHRC_DASK_WORKERS", 0, whole=True, zero=True))),
            dask_dashboard=env.get("OHRC_DASK_DASHBOARD") or cls.dask_dashboard,
        )
        if ":" not in settings.dask_dashboard:
            raise _error(f"OHRC_DASK_DASHBOARD must be host:port, got "
                         f"{settings.dask_dashboard!r}")
        if settings.job_nice > 19:
            raise _error(f"OHRC_JOB_NICE must be 0 to 19 (Unix niceness), got {settings.job_nice}")
        if settings.stale_s <= 2 * settings.heartbeat_s:
            raise _error(f"OHRC_JOB_STALE_S ({settings.stale_s:g}) must be more than twice "
                         f"OHRC_JOB_HEARTBEAT_S ({settings.heartbeat_s:g}), or live jobs "
                         "would be taken from their workers")
        return settings

    @property
    def local_dask_workers(self) -> int:
        """Worker processes of the local Dask cluster: the setting, or one per CPU core."""
        if self.dask_workers is not None:
            return self.dask_workers
        return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
            os.cpu_count() or 1)


def _number(env: Mapping[str, str], name: str, default: float, *, whole: bool = False,
            zero: bool = False) -> float:
    """A positive number (or zero, with ``zero``) from ``env[name]``, else ``default``."""
    text = env.get(name)
    if not text:
        return default
    try:
        value = int(text) if whole else float(text)
    except ValueError:
        value = -1
    if value < 0 or (value == 0 and not zero):
        kind = "whole number" if whole else "number"
        raise _error(f"{name} must be a {'non-negative' if zero else 'positive'} {kind}, "
                     f"got {text!r}")
    return value


def _error(message: str) -> Exception:
    from server.settings import SettingsError  # server.settings imports this module

    return SettingsError(message)
