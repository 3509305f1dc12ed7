"""Pydantic schemas of the REST API (separate from the database models).

Angles in degrees, longitudes 0..360 east, lengths in metres, times UTC.
"""
from __future__ import annotations

import json
from datetime import datetime
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator


class CameraOut(BaseModel):
    """The CSM ISD of a product; ``status`` is "ok" or "invalid: <reason>"."""

    model_config = ConfigDict(from_attributes=True)

    isd_path: str
    model_name: str | None
    sensor_name: str | None
    sha256: str
    status: str


class ProductOut(BaseModel):
    """One catalogued OHRC product (every label field, footprint, file and camera state)."""

    model_config = ConfigDict(from_attributes=True)

    id: str
    label_path: str
    label_format: str
    processing_level: str
    start_utc: datetime
    stop_utc: datetime
    lines: int
    samples: int
    data_type: str
    offset_bytes: int
    file_name: str | None
    file_size: int | None
    md5: str | None
    orbit_number: int | None
    line_time_s: float | None
    detector_pixel_width_m: float | None
    focal_length_m: float | None
    altitude_m: float | None
    pixel_resolution_m: float | None
    roll_deg: float | None
    pitch_deg: float | None
    yaw_deg: float | None
    sun_azimuth_deg: float | None
    sun_elevation_deg: float | None
    solar_incidence_deg: float | None
    orbit_direction: str | None
    footprint: dict[str, Any] | None = Field(
        validation_alias="footprint_geojson",
        description="GeoJSON Polygon (lon, lat); longitudes continuous across 0/360",
    )
    corners_source: str | None
    lon_min: float | None = Field(description="western edge; > lon_max when across 0/360")
    lon_max: float | None
    lat_min: float | None
    lat_max: float | None
    projection: str | None
    area: str | None
    job_id: str | None
    missing: list[str]
    image_status: str
    image_path: str | None
    camera: CameraOut | None

    @field_validator("footprint", mode="before")
    @classmethod
    def _parse_geojson(cls, value: Any) -> Any:
        return json.loads(value) if isinstance(value, str) else value


class ProductPage(BaseModel):
    """One page of products and the number of products matching the filters."""

    total: int
    limit: int
    offset: int
    items: list[ProductOut]


class ReferenceDtmOut(BaseModel):
    """A reference DTM: bounds in CRS metres, resolution in metres, lon/lat box in degrees."""

    model_config = ConfigDict(from_attributes=True)

    id: int
    path: str
    crs_wkt: str
    left: float
    bottom: float
    right: float
    top: float
    resolution_x: float
    resolution_y: float
    width: int
    height: int
    nodata_fraction: float
    lon_min: float | None
    lon_max: float | None
    lat_min: float | None
    lat_max: float | None


class IngestRequest(BaseModel):
    """Files or folders to ingest, each inside an archive root or the data directory."""

    paths: list[str] = Field(min_length=1)


class IngestLineOut(BaseModel):
    """The outcome for one file."""

    model_config = ConfigDict(from_attributes=True)

    path: str
    kind: str
    status: str
    product_id: str | None
    message: str


class IngestReportOut(BaseModel):
    """All report lines of an ingestion and the number of lines per status."""

    model_config = ConfigDict(from_attributes=True)

    lines: list[IngestLineOut]
    counts: dict[str, int]


class HealthOut(BaseModel):
    """Liveness and catalog size."""

    status: str
    version: str
    products: int
