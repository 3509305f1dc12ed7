"""The catalog database: SQLite pragmas and migrations that match the models."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext

from server.core.db import BUSY_TIMEOUT_MS, make_engine, upgrade_to_head
from server.core.models import Base
from server.core.settings import Settings


def test_sqlite_runs_in_wal_mode_with_busy_timeout_and_foreign_keys(settings: Settings):
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    with engine.connect() as connection:
        pragma = connection.exec_driver_sql
        assert pragma("PRAGMA journal_mode").scalar() == "wal"
        assert pragma("PRAGMA busy_timeout").scalar() == BUSY_TIMEOUT_MS
        assert pragma("PRAGMA foreign_keys").scalar() == 1
    engine.dispose()


def test_migrated_schema_equals_the_models(settings: Settings):
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    with engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        assert compare_metadata(context, Base.metadata) == []
    engine.dispose()


def test_upgrade_is_repeatable(settings: Settings):
    upgrade_to_head(settings.database_url)
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    with engine.connect() as connection:
        tables = set(engine.dialect.get_table_names(connection))
    engine.dispose()
    assert {"products", "cameras", "reference_dtms", "ingestion_events"} <= tables


def test_settings_from_environment(tmp_path):
    env = {
        "OHRC_DATA_DIR": str(tmp_path / "d"),
        "OHRC_ARCHIVE_ROOTS": f"{tmp_path}/a:{tmp_path}/b",
        "OHRC_PORT": "9000",
    }
    settings = Settings.from_env(env)
    assert settings.data_dir == (tmp_path / "d").resolve()
    assert settings.database_url == f"sqlite:///{settings.data_dir}/catalog.sqlite"
    assert settings.archive_roots == ((tmp_path / "a").resolve(), (tmp_path / "b").resolve())
    assert settings.allowed_roots[-1] == settings.data_dir
    assert (settings.host, settings.port) == ("127.0.0.1", 9000)
