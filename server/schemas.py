"""Pydantic schemas of the REST API (separate from the database models).

Angles in degrees, longitudes 0..360 east, lengths in metres, times UTC.
"""
from __future__ import annotations

import json
from dataclasses import fields
from datetime import datetime
from typing import Any, get_type_hints

from pydantic import BaseModel, ConfigDict, Field, create_model, field_validator

from pipeline.pairs import PairCriteria, PairFigures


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


class ScoreTermOut(BaseModel):
    """One named part of a pair's score: value 0..1, weight, contribution, reason."""

    name: str
    value: float
    weight: float
    contribution: float
    reason: str


class PairBase(BaseModel):
    """Catalog state of a pair: its id and verdict under the criteria in force."""

    model_config = ConfigDict(from_attributes=True)

    id: int
    score: float = Field(description="0..1, the sum of the terms' contributions")
    candidate: bool = Field(description="passes every hard criterion")
    recommended: bool = Field(description="a candidate with B/H in the recommended range")
    flags: list[str] = Field(description="risks, one sentence each")


def _pair_figure_fields() -> dict[str, Any]:
    """The ``PairFigures`` fields, as a pair row returns them."""
    return {name: (hint, ...) for name, hint in get_type_hints(PairFigures).items()}


PairOut = create_model(
    "PairOut", __base__=PairBase, __doc__="One stereo pair: every figure of "
    "pipeline.pairs.PairFigures (degrees, metres, hours) and its verdict.",
    **_pair_figure_fields())


class PairDetailOut(PairOut):  # type: ignore[misc, valid-type]
    """One pair with the explanation of its score and its common footprint."""

    terms: list[ScoreTermOut]
    rejections: list[str] = Field(description="the hard criteria it fails")
    common_footprint: dict[str, Any] | None = Field(
        description="GeoJSON Polygon (lon, lat); longitudes continuous across 0/360")


class PairPage(BaseModel):
    """One page of pairs and the number of pairs matching the filters."""

    total: int
    limit: int
    offset: int
    items: list[PairOut]  # type: ignore[valid-type]


class PairCountsOut(BaseModel):
    """Pairs in the table, candidates among them, recommended candidates."""

    model_config = ConfigDict(from_attributes=True)

    pairs: int
    candidates: int
    recommended: int


class PairCriteriaOut(BaseModel):
    """The pair criteria in force and the resulting counts."""

    criteria: dict[str, float]
    counts: PairCountsOut


PairCriteriaIn = create_model(
    "PairCriteriaIn", __config__=ConfigDict(extra="forbid"),
    __doc__="Criteria to change (the others keep their values): fractions, degrees, days.",
    **{f.name: (float | None, Field(None, ge=0)) for f in fields(PairCriteria)})
