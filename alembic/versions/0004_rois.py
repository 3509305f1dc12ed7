"""Saved regions of interest of stereo pairs.

Revision ID: 0004_rois
Revises: 0003_jobs
Create Date: 2026-12-14 00:00:00
"""
from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004_rois"
down_revision: str | None = "0003_jobs"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "rois",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("pair_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("left_window", sa.JSON(), nullable=False),
        sa.Column("right_window", sa.JSON(), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_rois"),
    )
    op.create_index("ix_rois_pair_id", "rois", ["pair_id"], unique=False)


def downgrade() -> None:
    op.drop_table("rois")
