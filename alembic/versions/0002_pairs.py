"""Stereo pairs of overlapping products; the criteria they are scored with and the pair
table's version (bumped by every change, for the listing's in-memory columns).

Revision ID: 0002_pairs
Revises: 0001_catalog
Create Date: 2025-01-02 00:00:00
"""
from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002_pairs"
down_revision: str | None = "0001_catalog"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

BBOX = ("lon_min", "lon_max", "lat_min", "lat_max")
"""The common footprint's bounding box (degrees, seam rule of server.core.models)."""

FLOATS = (
    "centroid_lon", "centroid_lat", "overlap_fraction", "overlap_area_m2",
    "baseline_m", "height_m", "b_over_h", "convergence_deg", "convergence_approx_deg",
    "expected_precision_m", "emission1_deg", "emission2_deg",
    "time_gap_hours", "gsd1_m", "gsd2_m", "gsd_ratio", "dem_posting_m", "score",
)
"""Pair figures every row has."""

OPTIONAL_FLOATS = (
    "b_over_h_error", "convergence_error_deg",
    "incidence1_deg", "incidence2_deg", "incidence_diff_deg",
    "sun_azimuth1_deg", "sun_azimuth2_deg", "sun_azimuth_diff_deg", "sun_elevation_min_deg",
    "phase1_deg", "phase2_deg",
)
"""Figures that need fields some products lack (sun angles), or only label-only rows have."""




def upgrade() -> None:
    op.create_table(
        "pairs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("left_id", sa.String(128), nullable=False),
        sa.Column("right_id", sa.String(128), nullable=False),
        sa.Column("geometry_source", sa.String(8), nullable=False),
        *(sa.Column(name, sa.Float(), nullable=False) for name in FLOATS),
        *(sa.Column(name, sa.Float(), nullable=True) for name in OPTIONAL_FLOATS),
        sa.Column("orbit_gap", sa.Integer(), nullable=False),
        sa.Column("candidate", sa.Boolean(), nullable=False),
        sa.Column("recommended", sa.Boolean(), nullable=False),
        sa.Column("computed_at", sa.DateTime(), nullable=False),
        *(sa.Column(name, sa.Float(), nullable=True) for name in BBOX),
        sa.ForeignKeyConstraint(["left_id"], ["products.id"],
                                name="fk_pairs_left_id_products", ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["right_id"], ["products.id"],
                                name="fk_pairs_right_id_products", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name="pk_pairs"),
        sa.UniqueConstraint("left_id", "right_id", name="uq_pairs_left_id"),
        sqlite_autoincrement=True,  # a removed pair's id is never given to another
    )
    op.create_index("ix_pairs_right_id", "pairs", ["right_id"], unique=False)

    op.create_table(
        "pair_state",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("criteria", sa.JSON(), nullable=True),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("updated_at", sa.DateTime(), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_pair_state"),
    )


def downgrade() -> None:
    op.drop_table("pair_state")
    op.drop_table("pairs")
