"""Database engine, sessions and migrations.

SQLite connections run in WAL mode (readers do not block the writer), wait up to
``BUSY_TIMEOUT_MS`` for a lock instead of failing, and enforce foreign keys. The
application's pool is sized for its request threads (``server.core.admission``); a request
holds its connection only while its route runs (``SessionDep``).
"""

from __future__ import annotations

from pathlib import Path

from alembic.config import Config
from sqlalchemy import Engine, create_engine, event, make_url
from sqlalchemy.orm import Session, sessionmaker

from alembic import command

ALEMBIC_DIR = Path(__file__).resolve().parents[2] / "alembic"
"""The migration scripts (``env.py``, ``versions/``) at the repository root."""

BUSY_TIMEOUT_MS = 10_000


def make_engine(
    url: str, *, pool_size: int | None = None, pool_timeout_s: float | None = None
) -> Engine:
    """An engine for ``url``; SQLite connections get the WAL, busy-timeout and FK pragmas.
    With ``pool_size``, the pool holds that many connections and no more, and a checkout
    waits at most ``pool_timeout_s`` (then sqlalchemy.exc.TimeoutError)."""
    options: dict = {}
    if pool_size is not None and make_url(url).database not in (None, "", ":memory:"):
        options = {
            "pool_size": pool_size,
            "max_overflow": 0,
            "pool_timeout": pool_timeout_s if pool_timeout_s is not None else 30.0,
        }
    engine = create_engine(url, pool_pre_ping=url.startswith("postgresql"), **options)
    if engine.dialect.name == "sqlite":
        event.listen(engine, "connect", _sqlite_pragmas)
    return engine


def _sqlite_pragmas(dbapi_connection, _connection_record) -> None:
    """Set the per-connection SQLite pragmas (WAL itself persists in the file)."""
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.close()


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    """Session factory bound to ``engine``; objects stay readable after commit."""
    return sessionmaker(engine, expire_on_commit=False)


def alembic_config(url: str) -> Config:
    """Alembic configuration without an ini file: the repository's scripts, the given URL."""
    config = Config()
    config.set_main_option("script_location", str(ALEMBIC_DIR))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return config


def upgrade_to_head(url: str) -> None:
    """Create or migrate the database at ``url`` to the newest schema."""
    command.upgrade(alembic_config(url), "head")
