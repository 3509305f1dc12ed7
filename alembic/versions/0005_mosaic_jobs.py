"""Mosaic jobs: a job need not name a left and right product (a mosaic job blends DEMs).

Revision ID: 0005_mosaic_jobs
Revises: 0004_rois
Create Date: 2026-12-20 00:00:00
"""
from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005_mosaic_jobs"
down_revision: str | None = "0004_rois"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

PRODUCT_COLUMNS = ("left_id", "right_id")


def upgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        for column in PRODUCT_COLUMNS:
            batch.alter_column(column, existing_type=sa.String(128), nullable=True)


def downgrade() -> None:
    """Back to products required: mosaic jobs (no products) are deleted first."""
    op.execute(sa.text("DELETE FROM jobs WHERE left_id IS NULL OR right_id IS NULL"))
    with op.batch_alter_table("jobs") as batch:
        for column in PRODUCT_COLUMNS:
            batch.alter_column(column, existing_type=sa.String(128), nullable=False)
