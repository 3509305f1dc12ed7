"""Catalog: products, cameras, reference DTMs, ingestion events.

Revision ID: 0001_catalog
Revises:
Create Date: 2025-01-01 00:00:00
"""
from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001_catalog"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


BBOX = ("lon_min", "lon_max", "lat_min", "lat_max")
"""Bounding-box columns in degrees, under the seam rule of server.core.models."""


def _bbox_columns() -> list[sa.Column]:
    return [sa.Column(name, sa.Float(), nullable=True) for name in BBOX]


def _create_indexes(table: str, columns: Sequence[str]) -> None:
    for column in columns:
        op.create_index(f"ix_{table}_{column}", table, [column], unique=False)


def upgrade() -> None:
    op.create_table(
        "products",
        sa.Column("id", sa.String(128), nullable=False),
        sa.Column("label_path", sa.Text(), nullable=False),
        sa.Column("label_format", sa.String(8), nullable=False),
        sa.Column("processing_level", sa.String(16), nullable=False),
        sa.Column("start_utc", sa.DateTime(), nullable=False),
        sa.Column("stop_utc", sa.DateTime(), nullable=False),
        sa.Column("lines", sa.Integer(), nullable=False),
        sa.Column("samples", sa.Integer(), nullable=False),
        sa.Column("data_type", sa.String(32), nullable=False),
        sa.Column("offset_bytes", sa.BigInteger(), nullable=False),
        sa.Column("file_name", sa.Text(), nullable=True),
        sa.Column("file_size", sa.BigInteger(), nullable=True),
        sa.Column("md5", sa.String(32), nullable=True),
        sa.Column("orbit_number", sa.Integer(), nullable=True),
        sa.Column("line_time_s", sa.Float(), nullable=True),
        sa.Column("detector_pixel_width_m", sa.Float(), nullable=True),
        sa.Column("focal_length_m", sa.Float(), nullable=True),
        sa.Column("altitude_m", sa.Float(), nullable=True),
        sa.Column("pixel_resolution_m", sa.Float(), nullable=True),
        sa.Column("roll_deg", sa.Float(), nullable=True),
        sa.Column("pitch_deg", sa.Float(), nullable=True),
        sa.Column("yaw_deg", sa.Float(), nullable=True),
        sa.Column("sun_azimuth_deg", sa.Float(), nullable=True),
        sa.Column("sun_elevation_deg", sa.Float(), nullable=True),
        sa.Column("solar_incidence_deg", sa.Float(), nullable=True),
        sa.Column("orbit_direction", sa.String(16), nullable=True),
        sa.Column("footprint_geojson", sa.Text(), nullable=True),
        sa.Column("corners_source", sa.String(16), nullable=True),
        sa.Column("projection", sa.Text(), nullable=True),
        sa.Column("area", sa.Text(), nullable=True),
        sa.Column("job_id", sa.Text(), nullable=True),
        sa.Column("missing", sa.JSON(), nullable=False),
        sa.Column("image_status", sa.String(16), nullable=False),
        sa.Column("image_path", sa.Text(), nullable=True),
        sa.Column("label_size", sa.BigInteger(), nullable=False),
        sa.Column("label_mtime_ns", sa.BigInteger(), nullable=False),
        sa.Column("label_sha256", sa.String(64), nullable=False),
        sa.Column("image_size", sa.BigInteger(), nullable=True),
        sa.Column("image_mtime_ns", sa.BigInteger(), nullable=True),
        sa.Column("ingested_at", sa.DateTime(), nullable=False),
        sa.Column("updated_at", sa.DateTime(), nullable=False),
        *_bbox_columns(),
        sa.PrimaryKeyConstraint("id", name="pk_products"),
        sa.UniqueConstraint("label_path", name="uq_products_label_path"),
    )
    _create_indexes(
        "products", ("processing_level", "start_utc", "stop_utc", "sun_elevation_deg", *BBOX)
    )

    op.create_table(
        "cameras",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("product_id", sa.String(128), nullable=False),
        sa.Column("isd_path", sa.Text(), nullable=False),
        sa.Column("model_name", sa.Text(), nullable=True),
        sa.Column("sensor_name", sa.Text(), nullable=True),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("size", sa.BigInteger(), nullable=False),
        sa.Column("mtime_ns", sa.BigInteger(), nullable=False),
        sa.Column("status", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(
            ["product_id"],
            ["products.id"],
            name="fk_cameras_product_id_products",
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name="pk_cameras"),
        sa.UniqueConstraint("product_id", name="uq_cameras_product_id"),
    )

    op.create_table(
        "reference_dtms",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("path", sa.Text(), nullable=False),
        sa.Column("crs_wkt", sa.Text(), nullable=False),
        sa.Column("left", sa.Float(), nullable=False),
        sa.Column("bottom", sa.Float(), nullable=False),
        sa.Column("right", sa.Float(), nullable=False),
        sa.Column("top", sa.Float(), nullable=False),
        sa.Column("resolution_x", sa.Float(), nullable=False),
        sa.Column("resolution_y", sa.Float(), nullable=False),
        sa.Column("width", sa.Integer(), nullable=False),
        sa.Column("height", sa.Integer(), nullable=False),
        sa.Column("nodata_fraction", sa.Float(), nullable=False),
        sa.Column("size", sa.BigInteger(), nullable=False),
        sa.Column("mtime_ns", sa.BigInteger(), nullable=False),
        sa.Column("ingested_at", sa.DateTime(), nullable=False),
        *_bbox_columns(),
        sa.PrimaryKeyConstraint("id", name="pk_reference_dtms"),
        sa.UniqueConstraint("path", name="uq_reference_dtms_path"),
    )
    _create_indexes("reference_dtms", BBOX)

    op.create_table(
        "ingestion_events",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("time", sa.DateTime(), nullable=False),
        sa.Column("path", sa.Text(), nullable=False),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("product_id", sa.String(128), nullable=True),
        sa.Column("message", sa.Text(), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_ingestion_events"),
    )
    _create_indexes("ingestion_events", ("time", "status"))


def downgrade() -> None:
    for table in ("ingestion_events", "reference_dtms", "cameras", "products"):
        op.drop_table(table)
