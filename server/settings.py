"""Application settings, read from the environment.

- ``OHRC_DATA_DIR``: the data directory (default ``./data``): catalog, browse pyramids, jobs.
- ``DATABASE_URL``: SQLAlchemy URL (default ``sqlite:///<data dir>/catalog.sqlite``).
- ``OHRC_ARCHIVE_ROOTS``: folders the server may read products from, separated by
  ``os.pathsep``; the data directory is always allowed too.
- ``OHRC_HOST`` / ``OHRC_PORT``: where ``ohrc serve`` listens (default 127.0.0.1:8000).
- ``OHRC_VISER_PORT`` (default 8081) / ``OHRC_VISER_HOST`` (default: the app's host): where
  the viser 3D view listens (``server.review.view3d``); viser has no access control.
- ``OHRC_API_TOKEN`` / ``OHRC_API_TOKEN_FILE``: access tokens; ``OHRC_CORS_ORIGINS``:
  origins allowed to call the API from a browser (``server.auth``); ``OHRC_SESSION_DAYS``:
  how long a browser's sign-in lasts (default 7 days, ``server.sessions``).
- ``OHRC_KERNELS``: Chandrayaan-2 SPICE kernels (a folder in any layout or a meta-kernel)
  from which ingest builds the camera of every product that has none (docs/cameras.md).
- ``OHRC_MIN_FREE_BYTES``: disk that must stay free in the data directory beyond a new
  job's estimated need (default 1 GB; ``server.jobs.files.check_free_space``).
- Job queue, worker and Dask settings: ``server.jobs.config``.
- How much the API serves at once (request threads, database pool, rendering slots, event
  streams): ``server.admission``.
"""
from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from fastapi import Request

from server.admission import AdmissionError, ServiceLimits
from server.auth import AccessConfigError, access_tokens, cors_origins
from server.jobs.config import JobSettings
from server.sessions import SESSION_DAYS


class SettingsError(ValueError):
    """An environment variable holds a value the application cannot use."""


@dataclass(frozen=True)
class Settings:
    """Resolved settings of one application instance."""

    data_dir: Path
    database_url: str
    archive_roots: tuple[Path, ...] = ()
    host: str = "127.0.0.1"
    port: int = 8000
    jobs: JobSettings = field(default_factory=JobSettings)
    viser_port: int = 8081
    viser_host: str | None = None
    api_tokens: tuple[str, ...] = field(default=(), repr=False)
    cors_origins: tuple[str, ...] = ()
    min_free_bytes: int = 1_000_000_000
    kernels: Path | None = None
    session_max_age_s: float = SESSION_DAYS * 86400
    service: ServiceLimits = field(default_factory=ServiceLimits)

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
        viser_port = env.get("OHRC_VISER_PORT", "8081")
        if not viser_port.isdigit():
            raise SettingsError(f"OHRC_VISER_PORT must be a port number, got {viser_port!r}")
        reserve = env.get("OHRC_MIN_FREE_BYTES", str(cls.min_free_bytes))
        if not reserve.isdigit():
            raise SettingsError(f"OHRC_MIN_FREE_BYTES must be a number of bytes, got {reserve!r}")
        try:
            tokens, origins = access_tokens(env), cors_origins(env)
        except AccessConfigError as exc:
            raise SettingsError(str(exc)) from None
        session_days = _positive(env, "OHRC_SESSION_DAYS", SESSION_DAYS)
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
            session_max_age_s=session_days * 86400,
            service=service,
        )

    @property
    def allowed_roots(self) -> tuple[Path, ...]:
        """Folders whose files the server may read: the archive roots and the data directory."""
        return (*self.archive_roots, self.data_dir)

    @property
    def unpack_root(self) -> Path:
        """Where ingest unpacks a download's zip (``server.unpack``): the first archive root,
        else ``<data dir>/archive``."""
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


def get_settings(request: Request) -> Settings:
    """FastAPI dependency: the settings the application was created with."""
    return request.app.state.settings
