"""PDS4 label records and product ids of synthetic OHRC images."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path

import numpy as np

from pipeline.camera import LinescanCamera
from pipeline.camera.surface import DemSurface
from pipeline.constants import MOON_RADIUS_M
from pipeline.formats.label import Corner, ProductLabel
from pipeline.geometry.geodesy import azimuth_elevation, xyz_to_lonlat
from pipeline.synthetic.cameras import FOCAL_LENGTH_MM, PIXEL_PITCH_MM, ImageGeometry
from pipeline.timeutil import et_to_utc


def product_id(start_et: float, level: str) -> str:
    """The OHRC file-name stem of an image starting at ``start_et``: ch2_ohr_n<r|c>p_..."""
    utc = et_to_utc(start_et)
    letter = {"raw": "r", "calibrated": "c"}[level]
    return f"ch2_ohr_n{letter}p_{utc:%Y%m%dT%H%M%S}{utc.microsecond // 100:04d}_d_img_d18"


def area_name(lat_deg: float) -> tuple[str, str]:
    """(projection, area) as OHRC labels name them for a latitude."""
    if lat_deg <= -60:
        return "Polar stereographic", "South Pole"
    if lat_deg >= 60:
        return "Polar stereographic", "North Pole"
    return "Equirectangular", "Equatorial"


def make_label(
    geometry: ImageGeometry,
    camera: LinescanCamera,
    dem: DemSurface,
    level: str,
    orbit_number: int,
    size_md5: tuple[int, str],
    path: Path,
) -> ProductLabel:
    """The label record of a rendered image, its values taken from the truth camera."""
    pid = product_id(geometry.start_time, level)
    start = et_to_utc(geometry.start_time)
    line, sample = 0.5 * geometry.lines, 0.5 * geometry.samples
    centre = camera.image_to_ground_dem([line, line], [sample, sample + 1], dem)
    position, velocity = camera.position_velocity(0.0)
    sun_azimuth, sun_elev = azimuth_elevation(centre[0], camera.sun_position(0.0)[0])
    corners = camera.image_to_ground_dem(
        [0.0, 0.0, geometry.lines, geometry.lines],
        [0.0, geometry.samples, geometry.samples, 0.0],
        dem,
    )
    lon, lat, _ = xyz_to_lonlat(corners)
    projection, area = area_name(float(np.mean(lat)))
    size, md5 = size_md5
    ul, ur, lr, ll = (Corner(float(a), float(o)) for a, o in zip(lat, lon))
    return ProductLabel(
        product_id=pid,
        label_path=path,
        label_format="pds4",
        processing_level=level,
        start_utc=start,
        stop_utc=start + timedelta(seconds=geometry.lines * geometry.line_time_s),
        lines=geometry.lines,
        samples=geometry.samples,
        data_type="UnsignedByte",
        offset_bytes=0,
        file_name=f"{pid}.img",
        file_size=size,
        md5=md5,
        orbit_number=orbit_number,
        line_time_s=round(geometry.line_time_s, 10),
        detector_pixel_width_m=round(PIXEL_PITCH_MM * 1e-3, 12),
        focal_length_m=round(FOCAL_LENGTH_MM * 1e-3, 12),
        altitude_m=round(float(np.linalg.norm(position[0]) - MOON_RADIUS_M), -1),
        pixel_resolution_m=round(float(np.linalg.norm(centre[1] - centre[0])), 2),
        roll_deg=round(geometry.roll_deg, 6),
        pitch_deg=round(geometry.pitch_deg, 6),
        yaw_deg=round(geometry.yaw_deg, 6),
        sun_azimuth_deg=round(float(sun_azimuth), 6),
        sun_elevation_deg=round(float(sun_elev), 6),
        solar_incidence_deg=round(90.0 - float(sun_elev), 6),
        orbit_direction="ascending" if velocity[0][2] > 0 else "descending",  # moving north
        corners=(ul, ur, lr, ll),
        corners_source="refined",
        projection=projection,
        area=area,
        job_id=f"OHRSYN{orbit_number:05d}{pid[-22:-12]}",
    )
