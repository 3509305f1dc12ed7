"""Every Alembic migration upgrades a populated database: from base to head, one revision
at a time (read from the scripts, so a new migration is covered without editing this
file), each table holding rows written at every earlier step; at head the application's
models read every row and the tiny archive ingests on top."""

from __future__ import annotations

import itertools
from datetime import datetime
from pathlib import Path

import sqlalchemy as sa
from alembic.script import ScriptDirectory
from sqlalchemy.orm import Session

from alembic import command
from server.catalog.ingest import ingest_paths
from server.core.db import alembic_config, make_engine, make_sessionmaker
from server.core.models import Base

WHEN = datetime(2026, 1, 2, 3, 4, 5)


def revisions_base_to_head(url: str) -> list[str]:
    """The revision ids in upgrade order."""
    script = ScriptDirectory.from_config(alembic_config(url))
    return [revision.revision for revision in reversed(list(script.walk_revisions()))]


def _value(column: sa.Column, serial: int, parents: dict[str, dict]):
    """A representative value of ``column`` for row ``serial`` (unique per row), the
    key of a row already written for a foreign key."""
    for key in column.foreign_keys:
        return parents[key.column.table.name][key.column.name]
    kind = column.type
    if isinstance(kind, sa.Boolean):
        return serial % 2 == 0
    if isinstance(kind, sa.Integer):
        return serial
    if isinstance(kind, (sa.Float, sa.Numeric)):
        return serial + 0.25
    if isinstance(kind, sa.DateTime):
        return WHEN
    if isinstance(kind, sa.JSON):  # null where allowed: it means "defaults" (criteria)
        return None if column.nullable else {}
    if isinstance(kind, sa.String):
        return f"r{serial}"[: kind.length or None]
    raise AssertionError(
        f"no representative value for {column.table.name}.{column.name} ({kind!r}): extend _value"
    )


def populate(engine: sa.Engine, serials: itertools.count) -> dict[str, int]:
    """Write one row into every table (parents first) and return the row counts."""
    metadata = sa.MetaData()
    metadata.reflect(engine)
    written: dict[str, dict] = {}
    with engine.begin() as connection:
        for table in metadata.sorted_tables:
            if table.name == "alembic_version":
                continue
            serial = next(serials)
            row = {
                column.name: _value(column, serial, written)
                for column in table.columns
                if not (
                    column.primary_key
                    and column.autoincrement is True
                    and isinstance(column.type, sa.Integer)
                )
            }
            key = connection.execute(table.insert().values(row)).inserted_primary_key
            written[table.name] = {**row, **dict(zip((c.name for c in table.primary_key), key))}
        return {
            table.name: connection.execute(
                sa.select(sa.func.count()).select_from(table)
            ).scalar_one()
            for table in metadata.sorted_tables
            if table.name != "alembic_version"
        }


def test_each_migration_upgrades_a_populated_database(database_url: str, tiny_archive: Path):
    config = alembic_config(database_url)
    engine = make_engine(database_url)
    serials = itertools.count(1)
    counts: dict[str, int] = {}
    revisions = revisions_base_to_head(database_url)
    assert revisions[:3] == ["0001_catalog", "0002_pairs", "0003_jobs"]
    for revision in revisions:
        command.upgrade(config, revision)
        after = populate(engine, serials)
        for table, before in counts.items():  # nothing written earlier was lost
            assert after.get(table, 0) >= before + 1, (revision, table)
        counts = after
    assert set(counts) == set(Base.metadata.tables)

    with make_sessionmaker(engine)() as session:
        for mapper in Base.registry.mappers:  # the models read the migrated rows
            rows = session.scalars(sa.select(mapper.class_)).all()
            assert len(rows) == counts[mapper.local_table.name], mapper.class_.__name__
        report = ingest_paths(session, [tiny_archive], [tiny_archive])
        assert not report.errors, report.errors
        _check_the_tiny_archive(session)
    engine.dispose()


def _check_the_tiny_archive(session: Session) -> None:
    products = session.execute(
        sa.text("SELECT count(*) FROM products WHERE image_status = 'ok' AND id LIKE 'ch2_ohr_%'")
    )
    assert products.scalar_one() == 3
    assert session.execute(sa.text("SELECT count(*) FROM pairs")).scalar_one() >= 1


def _job_products(engine: sa.Engine) -> list[tuple]:
    """(id, left_id, right_id) of every job, by id."""
    with engine.connect() as connection:
        return connection.execute(
            sa.text("SELECT id, left_id, right_id FROM jobs ORDER BY id")
        ).all()


def test_0005_keeps_the_jobs_and_lets_a_mosaic_job_have_no_products(database_url: str):
    config = alembic_config(database_url)
    engine = make_engine(database_url)
    command.upgrade(config, "0004_rois")
    populate(engine, itertools.count(1))
    before = _job_products(engine)
    command.upgrade(config, "0005_mosaic_jobs")
    jobs = sa.Table("jobs", sa.MetaData(), autoload_with=engine)
    assert jobs.c.left_id.nullable and jobs.c.right_id.nullable
    indexes = {index["name"] for index in sa.inspect(engine).get_indexes("jobs")}
    assert {"ix_jobs_left_id", "ix_jobs_right_id", "ix_jobs_state_created_at"} <= indexes
    row = {column.name: _value(column, 99, {}) for column in jobs.columns}
    with engine.begin() as connection:
        connection.execute(jobs.insert().values({**row, "left_id": None, "right_id": None}))
    assert _job_products(engine) == sorted([*before, ("r99", None, None)])
    command.downgrade(config, "0004_rois")  # the mosaic job goes, the stereo jobs stay
    assert _job_products(engine) == before
    engine.dispose()


def _cameras(engine: sa.Engine) -> list[tuple]:
    """(product_id, isd_path, source) of every camera, by product."""
    with engine.connect() as connection:
        return connection.execute(
            sa.text("SELECT product_id, isd_path, source FROM cameras ORDER BY product_id")
        ).all()


def test_0006_marks_the_cameras_as_isd_files_and_admits_label_rows(database_url: str):
    config = alembic_config(database_url)
    engine = make_engine(database_url)
    command.upgrade(config, "0005_mosaic_jobs")
    populate(engine, itertools.count(1))
    with engine.connect() as connection:
        before = connection.execute(sa.text("SELECT product_id, isd_path FROM cameras")).all()
    command.upgrade(config, "0006_camera_sources")
    assert _cameras(engine) == [(*row, "isd") for row in before]
    cameras = sa.Table("cameras", sa.MetaData(), autoload_with=engine)
    products = sa.Table("products", sa.MetaData(), autoload_with=engine)
    assert all(cameras.c[name].nullable for name in ("isd_path", "sha256", "size", "mtime_ns"))
    product = {column.name: _value(column, 99, {}) for column in products.columns}
    row = {
        column.name: _value(column, 99, {"products": product})
        for column in cameras.columns
        if column.name != "id"
    }
    label_row = {
        **row,
        **dict.fromkeys(("isd_path", "sha256", "size", "mtime_ns")),
        "source": "label",
    }
    with engine.begin() as connection:
        connection.execute(products.insert().values(product))
        connection.execute(cameras.insert().values(label_row))
    assert ("r99", None, "label") in _cameras(engine)
    counts = populate(engine, itertools.count(200))  # rows the products' copy would lose
    command.downgrade(config, "0005_mosaic_jobs")  # the label row goes, the rest stays
    with engine.connect() as connection:
        after = {
            table: connection.execute(sa.text(f"SELECT count(*) FROM {table}")).scalar_one()
            for table in counts
        }
    assert after == {**counts, "cameras": counts["cameras"] - 1}
    engine.dispose()
