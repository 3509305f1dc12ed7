"""Synthetic catalogs of OHRC footprints on polar-orbit tracks (no images), for the pair
search at scale.

Each product is a 3 km x 25 km strip (12000 samples x ~100000 lines at 0.25 m) along the
ground track of a polar orbit at 100 km: consecutive orbits shift westward by the Moon's
rotation (1.1 deg of longitude per 2-hour orbit). Most targets lie near the poles, where
OHRC images most and where all tracks meet.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from pipeline.constants import orbital_period_s
from pipeline.formats.label import Corner, ProductLabel
from pipeline.geometry.geodesy import lonlat_to_xyz, xyz_to_lonlat
from pipeline.pairs.footprints import local_basis
from pipeline.pairs.view import View

ALTITUDE_M = 100e3
SWATH_M = 3000.0
STRIP_M = 25000.0
EPOCH = datetime(2024, 1, 1, tzinfo=UTC)
TRACK_SHIFT_DEG = 1.1
STRIP_SECONDS = 16.0


def polar_track_views(
    count: int, seed: int = 0, polar_fraction: float = 0.7, polar_spread_deg: float = 5.5
) -> list[View]:
    """``count`` label-only views: ``polar_fraction`` of them centred within a few
    ``polar_spread_deg`` of a pole (half-normal colatitude), the rest uniform over the
    sphere; roll up to +/-25 deg, pitch 0 or +/-20 deg; sun angles of a polar morning."""
    rng = np.random.default_rng(seed)
    orbit = rng.integers(0, 4000, count)
    polar = rng.random(count) < polar_fraction
    colatitude = np.abs(rng.normal(0.0, polar_spread_deg, count))
    lat = np.where(
        polar,
        np.where(rng.random(count) < 0.5, 90.0, -90.0) * (1 - np.minimum(colatitude, 89.9) / 90.0),
        np.degrees(np.arcsin(rng.uniform(-1, 1, count))),
    )
    lon = (rng.uniform(0, 360, count) - TRACK_SHIFT_DEG * orbit) % 360.0
    roll = rng.uniform(-25, 25, count)
    pitch = rng.choice([-20.0, 0.0, 20.0], count)
    ascending = rng.random(count) < 0.5
    corners = _strip_corners(lon, lat, ascending)
    period = timedelta(seconds=float(orbital_period_s(ALTITUDE_M)))
    views = []
    for k in range(count):
        start = EPOCH + orbit[k] * period + timedelta(seconds=float(rng.uniform(0, 6000)))
        views.append(
            View(
                product_id=f"synfp_{k:06d}",
                start_utc=start,
                stop_utc=start + timedelta(seconds=STRIP_SECONDS),
                corners=tuple(map(tuple, corners[k].round(7))),
                orbit_number=int(orbit[k]),
                altitude_m=ALTITUDE_M,
                roll_deg=float(roll[k]),
                pitch_deg=float(pitch[k]),
                pixel_resolution_m=0.25,
                sun_azimuth_deg=float(rng.uniform(60, 120)),
                sun_elevation_deg=float(rng.uniform(2, 30)),
            )
        )
    return views


def _strip_corners(lon: np.ndarray, lat: np.ndarray, ascending: np.ndarray) -> np.ndarray:
    """Corners (N, 4, 2) lon, lat of strips centred at (lon, lat) along the meridian, in
    image order UL, UR, LR, LL (lines along the motion, samples along the orbit normal)."""
    centre = lonlat_to_xyz(lon, lat)
    north = local_basis(centre)[:, 1]
    along = np.where(ascending[:, None], north, -north)
    across = np.cross(centre / np.linalg.norm(centre, axis=-1, keepdims=True), along)
    half_along, half_across = 0.5 * STRIP_M, 0.5 * SWATH_M
    offsets = [
        (-half_along, -half_across),
        (-half_along, half_across),
        (half_along, half_across),
        (half_along, -half_across),
    ]
    points = np.stack([centre + a * along + c * across for a, c in offsets], axis=1)
    corner_lon, corner_lat, _ = xyz_to_lonlat(points)
    return np.stack([corner_lon, corner_lat], axis=-1)


def label_of(view: View) -> ProductLabel:
    """The label record of a synthetic footprint (no files behind it), for a catalog."""
    ul, ur, lr, ll = (Corner(lat, lon) for lon, lat in view.corners)
    elevation = view.sun_elevation_deg
    return ProductLabel(
        product_id=view.product_id,
        label_path=Path(f"/synthetic/{view.product_id}.xml"),
        label_format="pds4",
        processing_level="calibrated",
        start_utc=view.start_utc,
        stop_utc=view.stop_utc,
        lines=100_000,
        samples=12_000,
        data_type="UnsignedByte",
        offset_bytes=0,
        file_name=None,
        file_size=None,
        md5=None,
        orbit_number=view.orbit_number,
        line_time_s=STRIP_SECONDS / 100_000,
        detector_pixel_width_m=5.2e-6,
        focal_length_m=2.08,
        altitude_m=view.altitude_m,
        pixel_resolution_m=view.pixel_resolution_m,
        roll_deg=view.roll_deg,
        pitch_deg=view.pitch_deg,
        yaw_deg=0.0,
        sun_azimuth_deg=view.sun_azimuth_deg,
        sun_elevation_deg=view.sun_elevation_deg,
        solar_incidence_deg=None if elevation is None else 90.0 - elevation,
        orbit_direction=None,
        corners=(ul, ur, lr, ll),
        corners_source="refined",
        projection=None,
        area=None,
        job_id=None,
    )
