"""Application settings, read from the environment.

- ``OHRC_DATA_DIR``: the data directory (default ``./data``): catalog, browse pyramids, jobs.
- ``DATABASE_URL``: SQLAlchemy URL (default ``sqlite:///<data dir>/catalog.sqlite``).
- ``OHRC_ARCHIVE_ROOTS``: folders the server may read products from, separated by
  ``os.pathsep``; the data directory is always allowed too.
- ``OHRC_HOST`` / ``OHRC_PORT``: where ``ohrc serve`` listens (default 127.0.0.1:8000).
- ``OHRC_VISER_PORT`` (default: a free port per instance) / ``OHRC_VISER_HOST`` (default:
  the app's host): where the viser 3D view listens (``server.review.view3d``); viser has
  no access control.
- ``OHRC_API_TOKEN`` / ``OHRC_API_TOKEN_FILE``: access tokens; ``OHRC_CORS_ORIGINS``:
  origins allowed to call the API from a browser (``server.core.access``);
  ``OHRC_SESSION_DAYS``: how long a browser's sign-in lasts (default 7 days,
  ``server.api.sessions``).
- ``OHRC_KERNELS``: Chandrayaan-2 SPICE kernels (a folder in any layout or a meta-kernel)
  from which ingest builds the camera of every product that has none (docs/cameras.md).
- ``OHRC_BASEMAP``: the catalog map's user basemap: a GeoTIFF path (for example a lunar
  mosaic), served as tiles by the app, or an XYZ or WMTS (REST or KVP) tile URL template
  (``server.catalog.basemap``).
- ``OHRC_MIN_FREE_BYTES``: disk that must stay free in the data directory beyond a new
  job's estimated need (default 1 GB; ``server.jobs.files.check_free_space``).
- Job queue, worker and Dask settings (``JobSettings``):
  - ``OHRC_JOB_HEARTBEAT_S``: how often a worker writes the heartbeat of its jobs (2 s).
  - ``OHRC_JOB_STALE_S``: a running job whose heartbeat is older goes back to the queue
    (30 s).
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
- How much the API serves at once (request threads, database pool, rendering slots, event
  streams): ``server.core.admission``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from server.core.access import AccessConfigError, access_tokens, cors_origins
from server.core.admission import AdmissionError, ServiceLimits

SESSION_DAYS = 7.0
"""Default lifetime of a browser's sign-in (``OHRC_SESSION_DAYS``, days)."""


class SettingsError(ValueError):
    """An environment variable holds a value the application cannot use."""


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
            dask_workers=(
                None
                if not env.get("OHRC_DASK_WORKERS")
                else int(_number(env, "OHRC_DASK_WORKERS", 0, whole=True, zero=True))
            ),
            dask_dashboard=env.get("OHRC_DASK_DASHBOARD") or cls.dask_dashboard,
        )
        if ":" not in settings.dask_dashboard:
            raise _error(f"OHRC_DASK_DASHBOARD must be host:port, got {settings.dask_dashboard!r}")
        if settings.job_nice > 19:
            raise _error(f"OHRC_JOB_NICE must be 0 to 19 (Unix niceness), got {settings.job_nice}")
        if settings.stale_s <= 2 * settings.heartbeat_s:
            raise _error(
                f"OHRC_JOB_STALE_S ({settings.stale_s:g}) must be more than twice "
                f"OHRC_JOB_HEARTBEAT_S ({settings.heartbeat_s:g}), or live jobs "
                "would be taken from their workers"
            )
        return settings

    @property
    def local_dask_workers(self) -> int:
        """Worker processes of the local Dask cluster: the setting, or one per CPU core."""
        if self.dask_workers is not None:
            return self.dask_workers
        return (
            len(os.sched_getaffinity(0))
            if hasattr(os, "sched_getaffinity")
            else (os.cpu_count() or 1)
        )


def _number(
    env: Mapping[str, str], name: str, default: float, *, whole: bool = False, zero: bool = False
) -> float:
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
        raise _error(
            f"{name} must be a {'non-negative' if zero else 'positive'} {kind}, got {text!r}"
        )
    return value


def _error(message: str) -> Exception:
    return SettingsError(message)


@dataclass(frozen=True)
class Settings:
    """Resolved settings of one application instance."""

    data_dir: Path
    database_url: str
    archive_roots: tuple[Path, ...] = ()
    host: str = "127.0.0.1"
    port: int = 8000
    jobs: JobSettings = field(default_factory=JobSettings)
    viser_port: int = 0  # 0: a free port, chosen when the 3D view first starts
    viser_host: str | None = None
    api_tokens: tuple[str, ...] = field(default=(), repr=False)
    cors_origins: tuple[str, ...] = ()
    min_free_bytes: int = 1_000_000_000
    kernels: Path | None = None
    session_max_age_s: float = SESSION_DAYS * 86400
    service: ServiceLimits = field(default_factory=ServiceLimits)
    basemap: str | None = None

    @classmethod
    def from_env(
        cls, environ: Mapping[str, str] | None = None, *, data_dir: Path | str | None = None
    ) -> Settings:
        """Settings from environment variables; ``data_dir`` overrides ``OHRC_DATA_DIR``."""
        env = os.environ if environ is None else environ
        resolved_dir = Path(data_dir or env.get("OHRC_DATA_DIR") or "data").resolve()
        roots = env.get("OHRC_ARCHIVE_ROOTS", "")
        port = env.get("OHRC_PORT", "8000")
        if not port.isdigit():
            raise SettingsError(f"OHRC_PORT must be a port number, got {port!r}")
        viser_port = env.get("OHRC_VISER_PORT", "0")
        if not viser_port.isdigit():
            raise SettingsError(f"OHRC_VISER_PORT must be a port number, got {viser_port!r}")
        reserve = env.get("OHRC_MIN_FREE_BYTES", str(cls.min_free_bytes))
        if not reserve.isdigit():
            raise SettingsError(f"OHRC_MIN_FREE_BYTES must be a number of bytes, got {reserve!r}")
        try:
            tokens, origins = access_tokens(env), cors_origins(env)
        except AccessConfigError as exc:
            raise SettingsError(str(exc)) from None
        try:
            service = ServiceLimits.from_env(env)
        except AdmissionError as exc:
            raise SettingsError(str(exc)) from None
        return cls(
            data_dir=resolved_dir,
            database_url=env.get("DATABASE_URL") or sqlite_url(resolved_dir / "catalog.sqlite"),
            archive_roots=tuple(Path(p).resolve() for p in roots.split(os.pathsep) if p),
            host=env.get("OHRC_HOST", "127.0.0.1"),
            port=int(port),
            jobs=JobSettings.from_env(env),
            viser_port=int(viser_port),
            viser_host=env.get("OHRC_VISER_HOST") or None,
            api_tokens=tokens,
            cors_origins=origins,
            min_free_bytes=int(reserve),
            kernels=Path(env["OHRC_KERNELS"]).resolve() if env.get("OHRC_KERNELS") else None,
            session_max_age_s=_positive(env, "OHRC_SESSION_DAYS", SESSION_DAYS) * 86400,
            service=service,
            basemap=env.get("OHRC_BASEMAP") or None,
        )

    @property
    def allowed_roots(self) -> tuple[Path, ...]:
        """Folders whose files the server may read: the archive roots and the data directory."""
        return (*self.archive_roots, self.data_dir)

    @property
    def unpack_root(self) -> Path:
        """Where ingest unpacks a download's zip (``server.catalog.unpack``): the first
        archive root, else ``<data dir>/archive``."""
        return self.archive_roots[0] if self.archive_roots else self.data_dir / "archive"


def _positive(env: Mapping[str, str], name: str, default: float) -> float:
    """A positive finite number from the environment (``default`` when unset)."""
    text = env.get(name, "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        raise SettingsError(f"{name} must be a positive number, got {text!r}")
    return value


def sqlite_url(path: Path) -> str:
    """SQLAlchemy URL of an SQLite database file."""
    return f"sqlite:///{path}"
