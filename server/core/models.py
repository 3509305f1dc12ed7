"""Catalog tables (SQLAlchemy 2 typed models).

Longitudes are 0..360 east, latitudes -90..90, degrees. Bounding-box seam rule (shared by
products and reference DTMs, see ``pipeline.formats.dtm.LonLatBox``): a box that crosses the 0/360
meridian is stored with ``lon_min > lon_max`` (it covers lon_min..360 and 0..lon_max); a
footprint around a pole is stored as lon 0..360 reaching the pole. ``bbox_overlaps`` honours
the rule for both stored boxes and query boxes. Footprint GeoJSON keeps continuous
longitudes (a footprint across the seam may hold values past 360) so its polygon stays valid.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Literal, get_args

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Text,
    UniqueConstraint,
    and_,
    or_,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.sql.elements import ColumnElement
from sqlalchemy.types import TypeDecorator

from pipeline.geometry.geodesy import LonLatBox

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
        return value.astimezone(UTC).replace(tzinfo=None)

    def process_result_value(self, value: datetime | None, dialect) -> datetime | None:
        return None if value is None else value.replace(tzinfo=UTC)


def utc_now() -> datetime:
    """The current time, timezone-aware UTC."""
    return datetime.now(UTC)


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

    def bbox(self) -> LonLatBox | None:
        """The stored box, or None when the row has none (``set_bbox`` sets all four)."""
        if (
            self.lon_min is None
            or self.lon_max is None
            or self.lat_min is None
            or self.lat_max is None
        ):
            return None
        return LonLatBox(self.lon_min, self.lon_max, self.lat_min, self.lat_max)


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
    ancillary: Mapped[dict[str, str] | None] = mapped_column(JSON)  # formats.download kinds
    ingested_at: Mapped[datetime] = mapped_column(UtcDateTime)
    updated_at: Mapped[datetime] = mapped_column(UtcDateTime)

    camera: Mapped[Camera | None] = relationship(
        back_populates="product", cascade="all, delete-orphan", uselist=False
    )


CAMERA_SOURCES = ("isd", "spice", "oat", "label")
"""Where a product's camera comes from: an ISD file beside its label, one built from SPICE
kernels or from its ``.oat`` orbit and attitude file (written into the data directory), or
none (``label``: only the label's geometry is known)."""


class Camera(Base):
    """A product's CSM ISD and where it came from (``source``, one of ``CAMERA_SOURCES``).

    ``status`` is "ok", "invalid: <reason>" (an ISD that fails to load or belongs to another
    image), or, for a ``label`` row (no ISD file: no path or stamp), why there is none.
    ``report`` holds how a built camera was made (line time chosen and both values, kernels
    or OAT convention and misfit) or what was tried, and the inputs tried (``inputs``).
    The geolocation columns compare the camera with the download's longitude/latitude
    lattice (``pipeline.camera.geolocation``): median and largest ground offset (metres, on the
    ISD's sphere) over ``geolocation_points`` lattice points; None without a lattice.
    """

    __tablename__ = "cameras"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    product_id: Mapped[str] = mapped_column(
        String(128), ForeignKey("products.id", ondelete="CASCADE"), unique=True
    )
    isd_path: Mapped[str | None] = mapped_column(Text)
    model_name: Mapped[str | None] = mapped_column(Text)
    sensor_name: Mapped[str | None] = mapped_column(Text)
    sha256: Mapped[str | None] = mapped_column(String(64))
    size: Mapped[int | None] = mapped_column(BigInteger)
    mtime_ns: Mapped[int | None] = mapped_column(BigInteger)
    status: Mapped[str] = mapped_column(Text)
    source: Mapped[str] = mapped_column(String(8), server_default="isd")
    report: Mapped[dict | None] = mapped_column(JSON)
    geolocation_median_m: Mapped[float | None] = mapped_column(Float)
    geolocation_max_m: Mapped[float | None] = mapped_column(Float)
    geolocation_points: Mapped[int | None] = mapped_column(Integer)

    @property
    def built_isd(self) -> str | None:
        """The ISD of a camera built at ingest (in the data directory, not beside the label,
        so a job spec names it: ``pipeline.formats.product.open_side``); None for other sources."""
        return self.isd_path if self.source in ("spice", "oat") else None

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


class Pair(Base):
    """Two overlapping products and their stereo geometry over the centroid G of their
    common footprint (every field of ``pipeline.pairs.PairFigures``); left is the earlier
    acquisition, the box columns hold the common footprint's box. Angles in degrees,
    lengths metres, areas square metres, times hours.

    ``score``, ``candidate`` and ``recommended`` follow the criteria in ``pair_state``
    (rescored when they change); the explanation of the score and the common footprint
    polygon are derived when asked for (``server.catalog.pairs``). Listing filters and sorts run on
    in-memory columns (``server.catalog.pair_listing``), hence no index beyond the keys.
    """

    __tablename__ = "pairs"
    __table_args__ = (
        UniqueConstraint("left_id", "right_id"),
        {"sqlite_autoincrement": True},
    )  # ids of removed pairs are not reused

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    left_id: Mapped[str] = mapped_column(String(128), ForeignKey("products.id", ondelete="CASCADE"))
    right_id: Mapped[str] = mapped_column(
        String(128), ForeignKey("products.id", ondelete="CASCADE"), index=True
    )
    geometry_source: Mapped[str] = mapped_column(String(8))  # "isd" or "label"
    centroid_lon: Mapped[float] = mapped_column(Float)
    centroid_lat: Mapped[float] = mapped_column(Float)
    overlap_fraction: Mapped[float] = mapped_column(Float)
    overlap_area_m2: Mapped[float] = mapped_column(Float)
    baseline_m: Mapped[float] = mapped_column(Float)
    height_m: Mapped[float] = mapped_column(Float)
    b_over_h: Mapped[float] = mapped_column(Float)
    convergence_deg: Mapped[float] = mapped_column(Float)
    convergence_approx_deg: Mapped[float] = mapped_column(Float)
    expected_precision_m: Mapped[float] = mapped_column(Float)
    emission1_deg: Mapped[float] = mapped_column(Float)
    emission2_deg: Mapped[float] = mapped_column(Float)
    time_gap_hours: Mapped[float] = mapped_column(Float)
    gsd1_m: Mapped[float] = mapped_column(Float)
    gsd2_m: Mapped[float] = mapped_column(Float)
    gsd_ratio: Mapped[float] = mapped_column(Float)
    dem_posting_m: Mapped[float] = mapped_column(Float)
    score: Mapped[float] = mapped_column(Float)
    b_over_h_error: Mapped[float | None] = mapped_column(Float)
    convergence_error_deg: Mapped[float | None] = mapped_column(Float)
    incidence1_deg: Mapped[float | None] = mapped_column(Float)
    incidence2_deg: Mapped[float | None] = mapped_column(Float)
    incidence_diff_deg: Mapped[float | None] = mapped_column(Float)
    sun_azimuth1_deg: Mapped[float | None] = mapped_column(Float)
    sun_azimuth2_deg: Mapped[float | None] = mapped_column(Float)
    sun_azimuth_diff_deg: Mapped[float | None] = mapped_column(Float)
    sun_elevation_min_deg: Mapped[float | None] = mapped_column(Float)
    phase1_deg: Mapped[float | None] = mapped_column(Float)
    phase2_deg: Mapped[float | None] = mapped_column(Float)
    orbit_gap: Mapped[int] = mapped_column(Integer)
    candidate: Mapped[bool] = mapped_column(Boolean)
    recommended: Mapped[bool] = mapped_column(Boolean)
    computed_at: Mapped[datetime] = mapped_column(UtcDateTime)
    lon_min: Mapped[float | None] = mapped_column(Float)  # box of the common footprint,
    lon_max: Mapped[float | None] = mapped_column(Float)  # seam rule of LonLatBox
    lat_min: Mapped[float | None] = mapped_column(Float)
    lat_max: Mapped[float | None] = mapped_column(Float)


class PairState(Base):
    """One row (id 1): the pair criteria in force as a JSON object of
    ``pipeline.pairs.PairCriteria`` fields (NULL: the defaults), and the pair table's
    version, bumped in the transaction of every change to the table."""

    __tablename__ = "pair_state"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    criteria: Mapped[dict | None] = mapped_column(JSON)
    version: Mapped[int] = mapped_column(Integer)
    updated_at: Mapped[datetime] = mapped_column(UtcDateTime)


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


JobState = Literal["queued", "running", "succeeded", "failed", "cancelled"]
JOB_STATES: tuple[str, ...] = get_args(JobState)
"""Job states; a job moves queued -> running -> one of the last three (retry: back to
queued; a running job whose worker vanished: back to queued)."""
JobKind = Literal["stereo", "mosaic"]
JOB_KINDS: tuple[str, ...] = get_args(JobKind)
"""What a job runs, as its spec's ``kind`` says (absent: stereo): the stereo chain over a
pair and its crop windows, or a mosaic of finished DEMs (``pipeline.pipelines.mosaic``)."""


def job_kind(spec: dict) -> str:
    """The kind of job ``spec`` describes: its ``kind``, stereo when it has none."""
    return spec.get("kind", JOB_KINDS[0])


class Job(Base):
    """One pipeline run (docs/architecture.md, Layers): the stereo chain over a pair and its crop
    windows, or a mosaic of DEMs (no products: ``left_id``, ``right_id`` None); its folder
    is ``<data dir>/jobs/<id>/``. ``spec`` is what the pipeline reads (``job.json``),
    ``selection`` the stages to run (``FIRST..LAST``, None for all). ``progress`` is the
    fraction of the job done, ``stage_progress`` the fraction of each stage."""

    __tablename__ = "jobs"
    __table_args__ = (Index("ix_jobs_state_created_at", "state", "created_at"),)

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    state: Mapped[str] = mapped_column(String(16))
    left_id: Mapped[str | None] = mapped_column(String(128), index=True)  # no FK: jobs
    right_id: Mapped[str | None] = mapped_column(String(128), index=True)  # outlive rows
    pair_id: Mapped[int | None] = mapped_column(Integer, index=True)
    spec: Mapped[dict] = mapped_column(JSON)
    selection: Mapped[str | None] = mapped_column(String(64))
    stage: Mapped[str | None] = mapped_column(String(32))
    stage_started_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    progress: Mapped[float] = mapped_column(Float)
    stage_progress: Mapped[dict] = mapped_column(JSON)
    attempts: Mapped[int] = mapped_column(Integer)  # claims by a worker
    worker_id: Mapped[str | None] = mapped_column(String(128))
    heartbeat_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    cancel_requested: Mapped[bool] = mapped_column(Boolean)
    error_stage: Mapped[str | None] = mapped_column(String(32))
    error_message: Mapped[str | None] = mapped_column(Text)
    dask_dashboard: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime)
    started_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    finished_at: Mapped[datetime | None] = mapped_column(UtcDateTime)

    @property
    def kind(self) -> str:
        """One of JOB_KINDS, from the spec."""
        return job_kind(self.spec)

    @property
    def name(self) -> str | None:
        """The name the user gave a mosaic job (None for a stereo job)."""
        return self.spec.get("name")


class Roi(Base):
    """A saved region of interest of a pair: its crop windows <x, y, width, height> in
    full-image pixels (the right one None: proposed when a job runs).

    ``pair_id`` is indexed but not a foreign key: the pair table deletes and re-inserts a
    product's pairs under their ids at every update and rebuild (``server.catalog.pairs``), which
    a foreign key would cascade into (losing the ROIs) or refuse. Pair ids are never given
    to another pair, so an ROI cannot move to another pair; the API lists the ROIs of
    pairs that exist.
    """

    __tablename__ = "rois"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    pair_id: Mapped[int] = mapped_column(Integer, index=True)
    name: Mapped[str] = mapped_column(String(200))
    left_window: Mapped[list[int]] = mapped_column(JSON)
    right_window: Mapped[list[int] | None] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime)
