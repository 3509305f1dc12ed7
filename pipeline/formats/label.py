"""The typed record of one OHRC product label, whatever format it was read from.

Units are SI throughout (metres, seconds, degrees for angles); longitudes are 0..360 east.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path


@dataclass(frozen=True)
class Corner:
    """One footprint corner: planetocentric latitude and longitude (0..360 east), degrees."""

    lat: float
    lon: float


@dataclass(frozen=True)
class ProductLabel:
    """Everything the catalog and the pipeline need from an OHRC label.

    Optional fields are None when the label lacks them (or holds the ISIS importer's -1
    default); their names are listed in ``missing``. ``corners`` are in image order
    upper-left, upper-right, lower-right, lower-left (first line is "upper", first sample
    is "left").
    """

    product_id: str
    label_path: Path
    label_format: str  # "pds4" or "isis"
    processing_level: str  # "raw" or "calibrated"
    start_utc: datetime  # timezone-aware, UTC
    stop_utc: datetime
    lines: int
    samples: int
    data_type: str  # PDS4 name, e.g. "UnsignedByte"
    offset_bytes: int
    file_name: str | None
    file_size: int | None  # bytes, as the label states it
    md5: str | None
    orbit_number: int | None
    line_time_s: float | None  # seconds per line
    detector_pixel_width_m: float | None
    focal_length_m: float | None
    altitude_m: float | None  # spacecraft altitude, metres
    pixel_resolution_m: float | None  # metres per pixel
    roll_deg: float | None
    pitch_deg: float | None
    yaw_deg: float | None
    sun_azimuth_deg: float | None
    sun_elevation_deg: float | None
    solar_incidence_deg: float | None
    orbit_direction: str | None  # "ascending" or "descending"
    corners: tuple[Corner, Corner, Corner, Corner] | None
    corners_source: str | None  # "refined", "system" or None
    projection: str | None
    area: str | None
    job_id: str | None
    missing: tuple[str, ...] = field(default=())

    @property
    def image_path(self) -> Path | None:
        """Where the label says its image file is (next to the label), or None."""
        return self.label_path.parent / self.file_name if self.file_name else None
