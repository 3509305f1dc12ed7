"""Catalog tables (SQLAlchemy 2 typed models).

Longitudes are 0..360 east, latitudes -90..90, degrees. Bounding-box seam rule (shared by
products and reference DTMs, see ``pipeline.dtm.LonLatBox``): a box that crosses the 0/360
meridian is stored with ``lon_min > lon_max`` (it covers lon_min..360 and 0..lon_max); a
footprint around a pole is stored as lon 0..360 reaching the pole. ``bbox_overlaps`` honours
the rule for both stored boxes and query boxes. Footprint GeoJSON keeps continuous
longitudes (a footprint across the seam may hold values past 360) so its polygon stays valid.
"""
from __future__ import annotations

from datetime import datetime, timezone

from sqlalchemy import (
    JSON,
    BigInteger,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    MetaData,
    String,
    Text,
    and_,
    or_,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.sql.elements import ColumnElement
from sqlalchemy.types import TypeDecorator

from pipeline.geodesy import LonLatBox

NAMING_CONVENTION = {
    "ix": "ix_%(table_name)s_%(column_0_name)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    """Declarative base with deterministic constraint names (for migrations)."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class UtcDateTime(TypeDecorator[datetime]):
    """Timezone-aware UTC datetimes, stored as naive UTC on every backend."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError(f"naive datetime {value.isoformat()}: give a timezone-aware UTC time")
        return value.astimezone(timezone.utc).replace(tzinfo=None)

    def process_result_value(self, value: datetime | None, dialect) -> datetime | None:
        return None if value is None else value.replace(tzinfo=timezone.utc)


def utc_now() -> datetime:
    """The current time, timezone-aware UTC."""
    return datetime.now(timezone.utc)


class BBoxColumns:
    """Indexed longitude/latitude bounding box (degrees), stored under the seam rule."""

    lon_min: Mapped[float | None] = mapped_column(Float, index=True)
    lon_max: Mapped[float | None] = mapped_column(Float, index=True)
    lat_min: Mapped[float | None] = mapped_column(Float, index=True)
    lat_max: Mapped[float | None] = mapped_column(Float, index=True)

    def set_bbox(self, box: LonLatBox | None) -> None:
        """Store ``box`` (or clear the columns when None)."""
        self.lon_min = box.lon_min if box else None
        self.lon_max = box.lon_max if box else None
        self.lat_min = box.lat_min if box else None
        self.lat_max = box.lat_max if box else None


class Product(BBoxColumns, Base):
    """One catalogued OHRC product: every ``ProductLabel`` field plus catalog state."""

    __tablename__ = "products"

    id: Mapped[str] = mapped_column(String(128), primary_key=True)  # ProductLabel.product_id
    label_path: Mapped[str] = mapped_column(Text, unique=True)
    label_format: Mapped[str] = mapped_column(String(8))
    processing_level: Mapped[str] = mapped_column(String(16), index=True)
    start_utc: Mapped[datetime] = mapped_column(UtcDateTime, index=True)
    stop_utc: Mapped[datetime] = mapped_column(UtcDateTime, index=True)
    lines: Mapped[int] = mapped_column(Integer)
    samples: Mapped[int] = mapped_column(Integer)
    data_type: Mapped[str] = mapped_column(String(32))
    offset_bytes: Mapped[int] = mapped_column(BigInteger)
    file_name: Mapped[str | None] = mapped_column(Text)
    file_size: Mapped[int | None] = mapped_column(BigInteger)
    md5: Mapped[str | None] = mapped_column(String(32))
    orbit_number: Mapped[int | None] = mapped_column(Integer)
    line_time_s: Mapped[float | None] = mapped_column(Float)
    detector_pixel_width_m: Mapped[float | None] = mapped_column(Float)
    focal_length_m: Mapped[float | None] = mapped_column(Float)
    altitude_m: Mapped[float | None] = mapped_column(Float)
    pixel_resolution_m: Mapped[float | None] = mapped_column(Float)
    roll_deg: Mapped[float | None] = mapped_column(Float)
    pitch_deg: Mapped[float | None] = mapped_column(Float)
    yaw_deg: Mapped[float | None] = mapped_column(Float)
    sun_azimuth_deg: Mapped[float | None] = mapped_column(Float)
    sun_elevation_deg: Mapped[float | None] = mapped_column(Float, index=True)
    solar_incidence_deg: Mapped[float | None] = mapped_column(Float)
    orbit_direction: Mapped[str | None] = mapped_column(String(16))
    footprint_geojson: Mapped[str | None] = mapped_column(Text)  # Polygon, corners in image order
    corners_source: Mapped[str | None] = mapped_column(String(16))
    projection: Mapped[str | None] = mapped_column(Text)
    area: Mapped[str | None] = mapped_column(Text)
    job_id: Mapped[str | None] = mapped_column(Text)
    missing: Mapped[list[str]] = mapped_column(JSON)  # names of label fields that were absent
    image_status: Mapped[str] = mapped_column(String(16))  # "ok" or "image missing"
    image_path: Mapped[str | None] = mapped_column(Text)
    label_size: Mapped[int] = mapped_column(BigInteger)
    label_mtime_ns: Mapped[int] = mapped_column(BigInteger)
    label_sha256: Mapped[str] = mapped_column(String(64))
    image_size: Mapped[int | None] = mapped_column(BigInteger)
    image_mtime_ns: Mapped[int | None] = mapped_column(BigInteger)
    ingested_at: Mapped[datetime] = mapped_column(UtcDateTime)
    updated_at: Mapped[datetime] = mapped_column(UtcDateTime)

    camera: Mapped[Camera | None] = relationship(
        back_populates="product", cascade="all, delete-orphan", uselist=False
    )


class Camera(Base):
    """The CSM ISD found next to a product's label; ``status`` is "ok" or "invalid: <reason>"."""

    __tablename__ = "cameras"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    product_id: Mapped[str] = mapped_column(
        String(128), ForeignKey("products.id", ondelete="CASCADE"), unique=True
    )
    isd_path: Mapped[str] = mapped_column(Text)
    model_name: Mapped[str | None] = mapped_column(Text)
    sensor_name: Mapped[str | None] = mapped_column(Text)
    sha256: Mapped[str] = mapped_column(String(64))
    size: Mapped[int] = mapped_column(BigInteger)
    mtime_ns: Mapped[int] = mapped_column(BigInteger)
    status: Mapped[str] = mapped_column(Text)

    product: Mapped[Product] = relationship(back_populates="camera")


class ReferenceDtm(BBoxColumns, Base):
    """A reference DTM GeoTIFF: bounds (left, bottom, right, top) and resolution in metres."""

    __tablename__ = "reference_dtms"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    path: Mapped[str] = mapped_column(Text, unique=True)
    crs_wkt: Mapped[str] = mapped_column(Text)
    left: Mapped[float] = mapped_column(Float)
    bottom: Mapped[float] = mapped_column(Float)
    right: Mapped[float] = mapped_column(Float)
    top: Mapped[float] = mapped_column(Float)
    resolution_x: Mapped[float] = mapped_column(Float)
    resolution_y: Mapped[float] = mapped_column(Float)
    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)
    nodata_fraction: Mapped[float] = mapped_column(Float)
    size: Mapped[int] = mapped_column(BigInteger)
    mtime_ns: Mapped[int] = mapped_column(BigInteger)
    ingested_at: Mapped[datetime] = mapped_column(UtcDateTime)


class IngestionEvent(Base):
    """One report line of an ingestion: added, updated, unchanged, skipped or error."""

    __tablename__ = "ingestion_events"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    time: Mapped[datetime] = mapped_column(UtcDateTime, index=True)
    path: Mapped[str] = mapped_column(Text)
    kind: Mapped[str] = mapped_column(String(16))
    status: Mapped[str] = mapped_column(String(16), index=True)
    product_id: Mapped[str | None] = mapped_column(String(128))  # no FK: events outlive rows
    message: Mapped[str] = mapped_column(Text)


def bbox_overlaps(model: type[BBoxColumns], box: LonLatBox) -> ColumnElement[bool]:
    """SQL condition: the row's stored box overlaps ``box``, both under the seam rule.

    Rows without a box (no footprint) never match.
    """
    wraps = model.lon_min > model.lon_max
    if box.crosses_seam:  # query covers box.lon_min..360 and 0..box.lon_max
        lon_ok = or_(wraps, model.lon_max >= box.lon_min, model.lon_min <= box.lon_max)
    else:
        lon_ok = or_(
            and_(~wraps, model.lon_min <= box.lon_max, model.lon_max >= box.lon_min),
            and_(wraps, or_(model.lon_min <= box.lon_max, model.lon_max >= box.lon_min)),
        )
    lat_ok = and_(model.lat_min <= box.lat_max, model.lat_max >= box.lat_min)
    return and_(model.lon_min.is_not(None), lon_ok, lat_ok)
