"""Camera sources: where each product's camera came from (``isd`` beside the label, built
from ``spice`` kernels or its ``oat`` file, or ``label`` when there is none), the build
report, the geolocation check against the download's longitude/latitude lattice, and each
product's ancillary files. A ``label`` row has no ISD file, hence no path or stamp.

The products table is altered in place, never copied: on SQLite a copy drops the old table,
and with foreign keys on that deletes every camera and pair of its products.

Revision ID: 0006_camera_sources
Revises: 0005_mosaic_jobs
Create Date: 2026-12-22 00:00:00
"""
from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006_camera_sources"
down_revision: str | None = "0005_mosaic_jobs"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

FILE_COLUMNS = (("isd_path", sa.Text()), ("sha256", sa.String(64)),
                ("size", sa.BigInteger()), ("mtime_ns", sa.BigInteger()))
"""The ISD file's path and stamp: absent for a ``label`` camera."""
GEOLOCATION_COLUMNS = (("geolocation_median_m", sa.Float()),
                       ("geolocation_max_m", sa.Float()),
                       ("geolocation_points", sa.Integer()))


def upgrade() -> None:
    with op.batch_alter_table("cameras") as batch:
        batch.add_column(sa.Column("source", sa.String(8), nullable=False,
                                   server_default="isd"))  # every earlier row: an ISD file
        batch.add_column(sa.Column("report", sa.JSON(), nullable=True))
        for name, kind in GEOLOCATION_COLUMNS:
            batch.add_column(sa.Column(name, kind, nullable=True))
        for name, kind in FILE_COLUMNS:
            batch.alter_column(name, existing_type=kind, nullable=True)
    with op.batch_alter_table("products", recreate="never") as batch:  # module doc
        batch.add_column(sa.Column("ancillary", sa.JSON(), nullable=True))


def downgrade() -> None:
    """Back to ISD files only: ``label`` cameras (no file) are deleted first."""
    op.execute(sa.text("DELETE FROM cameras WHERE isd_path IS NULL"))
    with op.batch_alter_table("products", recreate="never") as batch:
        batch.drop_column("ancillary")
    with op.batch_alter_table("cameras") as batch:
        for name, kind in FILE_COLUMNS:
            batch.alter_column(name, existing_type=kind, nullable=False)
        for name, _ in GEOLOCATION_COLUMNS:
            batch.drop_column(name)
        batch.drop_column("report")
        batch.drop_column("source")
