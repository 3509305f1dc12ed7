"""Lunar body-fixed coordinates on the reference sphere: conversions and local frames.

Body-fixed (IAU_MOON) Cartesian coordinates are metres from the Moon's centre. Latitudes
are planetocentric, longitudes 0..360 east, heights metres above the 1737.4 km sphere.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pyproj import CRS
from pyproj.crs import ProjectedCRS

from pipeline.constants import MOON_RADIUS_M

MOON_GEOGRAPHIC = "IAU_2015:30100"
"""PROJ's IAU 2015 lunar sphere (radius 1737.4 km): geographic CRS, planetocentric latitude."""
_SPHERE_TOLERANCE_M = 1.0


def lonlat_to_xyz(
    lon_deg: ArrayLike,
    lat_deg: ArrayLike,
    height_m: ArrayLike = 0.0,
    radius_m: float = MOON_RADIUS_M,
) -> np.ndarray:
    """Body-fixed (..., 3) metres of points at longitude, latitude (deg) and height (m)."""
    lon, lat = np.radians(lon_deg), np.radians(lat_deg)
    r = radius_m + np.asarray(height_m, dtype=float)
    return np.stack(
        [r * np.cos(lat) * np.cos(lon), r * np.cos(lat) * np.sin(lon), r * np.sin(lat)], axis=-1
    )


def xyz_to_lonlat(
    xyz: np.ndarray, radius_m: float = MOON_RADIUS_M
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Longitude (0..360 east, deg), planetocentric latitude (deg), height (m) of body-fixed
    points."""
    xyz = np.asarray(xyz, dtype=float)
    r = np.linalg.norm(xyz, axis=-1)
    lat = np.degrees(np.arcsin(xyz[..., 2] / r))
    lon = np.degrees(np.arctan2(xyz[..., 1], xyz[..., 0])) % 360.0
    return lon, lat, r - radius_m


def enu_basis(xyz: np.ndarray) -> np.ndarray:
    """Local east, north, up unit vectors (..., 3, 3) at body-fixed points (rows e, n, u)."""
    up = xyz / np.linalg.norm(xyz, axis=-1, keepdims=True)
    pole = np.array([0.0, 0.0, 1.0])
    east = np.cross(pole, up)
    east /= np.linalg.norm(east, axis=-1, keepdims=True)
    north = np.cross(up, east)
    return np.stack([east, north, up], axis=-2)


def azimuth_elevation(
    origin_xyz: np.ndarray, target_xyz: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth (deg clockwise from north, 0..360) and elevation (deg above the local
    horizontal of the sphere) of targets seen from origins, both body-fixed metres."""
    basis = enu_basis(origin_xyz)
    d = np.asarray(target_xyz) - origin_xyz
    local = np.einsum("...ij,...j->...i", basis, d)
    azimuth = np.degrees(np.arctan2(local[..., 0], local[..., 1])) % 360.0
    elevation = np.degrees(np.arctan2(local[..., 2], np.hypot(local[..., 0], local[..., 1])))
    return azimuth, elevation


def ray_sphere(
    origin: np.ndarray, direction: np.ndarray, radius_m: np.ndarray | float
) -> np.ndarray:
    """Nearest intersection (N, 3) of rays (unit directions) with a centred sphere.

    Rays that miss get NaN coordinates.
    """
    b = np.einsum("...i,...i->...", origin, direction)
    c = np.einsum("...i,...i->...", origin, origin) - np.asarray(radius_m) ** 2
    disc = b * b - c
    with np.errstate(invalid="ignore"):
        distance = -b - np.sqrt(disc)
    distance = np.where((disc >= 0) & (distance > 0), distance, np.nan)
    return origin + distance[..., None] * direction


@dataclass(frozen=True)
class LonLatBox:
    """Planetocentric bounding box in degrees: longitudes 0..360 east, latitudes -90..90.

    Seam rule: a box that crosses the 0/360 meridian has ``lon_min > lon_max`` and covers
    lon_min..360 together with 0..lon_max. A box around a pole covers every longitude (0..360)
    and reaches that pole.
    """

    lon_min: float
    lon_max: float
    lat_min: float
    lat_max: float

    @property
    def crosses_seam(self) -> bool:
        """True when the box wraps across longitude 0/360."""
        return self.lon_min > self.lon_max


def lonlat_bbox(lons: Sequence[float], lats: Sequence[float]) -> LonLatBox:
    """Bounding box of a closed ring of points given in ring order (degrees).

    The longitude range is the smallest arc holding every point, so a ring across 0/360 gets
    ``lon_min > lon_max``; a ring that winds around a pole covers 0..360 and reaches the pole.
    Consecutive points are assumed less than 180 degrees of longitude apart.
    """
    lon = np.mod(np.asarray(lons, dtype=float), 360.0)
    lat = np.asarray(lats, dtype=float)
    steps = (np.diff(np.append(lon, lon[0])) + 180.0) % 360.0 - 180.0
    if abs(steps.sum()) > 180.0:  # the ring winds once around a pole
        pole = 90.0 if lat.mean() > 0 else -90.0
        return LonLatBox(0.0, 360.0, float(min(lat.min(), pole)), float(max(lat.max(), pole)))
    ordered = np.sort(lon)
    gaps = np.diff(np.append(ordered, ordered[0] + 360.0))
    widest = int(np.argmax(gaps))  # the arc outside the box starts after this point
    return LonLatBox(
        lon_min=float(ordered[(widest + 1) % len(ordered)]),
        lon_max=float(ordered[widest]),
        lat_min=float(lat.min()),
        lat_max=float(lat.max()),
    )


def local_crs(lon_deg: float, lat_deg: float) -> str:
    """WKT of the local stereographic projection centred on a site, on the IAU 2015 lunar
    sphere (docs/architecture.md, Conventions)."""
    return moon_crs(
        f"+proj=stere +lat_0={lat_deg:.9f} +lon_0={lon_deg:.9f} +k=1 +x_0=0 +y_0=0 "
        f"+R={MOON_RADIUS_M:.0f} +units=m +no_defs"
    )


def moon_crs(crs: str) -> str:
    """WKT of ``crs`` with its datum named: a CRS on an unnamed sphere of the Moon's radius
    (a ``+R=1737400`` PROJ string, GDAL's "unknown" datum) rebuilt on PROJ's IAU 2015 lunar
    sphere with the same projection, so that GDAL and QGIS report the Moon; any other CRS
    (already named, another body) is returned unchanged."""
    parsed = CRS.from_user_input(crs)
    ellipsoid = parsed.ellipsoid
    unnamed = parsed.datum is not None and parsed.datum.name in ("unknown", "")
    lunar = (
        ellipsoid is not None
        and abs(ellipsoid.semi_major_metre - MOON_RADIUS_M) < _SPHERE_TOLERANCE_M
        and abs(ellipsoid.semi_minor_metre - MOON_RADIUS_M) < _SPHERE_TOLERANCE_M
    )
    if not (unnamed and lunar):
        return crs
    base = CRS.from_user_input(MOON_GEOGRAPHIC)
    if parsed.is_geographic:
        return base.to_wkt()
    if not parsed.is_projected or parsed.coordinate_operation is None:
        return crs
    conversion = parsed.coordinate_operation
    name = f"Moon (2015) - Sphere / {conversion.method_name}"
    return ProjectedCRS(conversion=conversion, geodetic_crs=base, name=name).to_wkt()


@dataclass(frozen=True)
class LocalFrame:
    """The local stereographic frame of a site: x east, y north (m), h above the sphere.

    Equal to PROJ's ``+proj=stere +lat_0 +lon_0 +k=1 +R=1737400``: a body-fixed point whose
    unit vector has components (e, n, u) in the site's east-north-up basis maps to
    x = 2R e / (1 + u), y = 2R n / (1 + u).
    """

    basis: np.ndarray  # (3, 3) rows east, north, up at the site centre (body-fixed)

    @classmethod
    def at(cls, lon_deg: float, lat_deg: float) -> LocalFrame:
        return cls(enu_basis(lonlat_to_xyz(lon_deg, lat_deg)))

    def to_local(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, h) metres of body-fixed points (N, 3)."""
        r = np.linalg.norm(xyz, axis=-1)
        e, n, u = (self.basis @ (np.asarray(xyz).T / r)).reshape(3, -1)
        return 2 * MOON_RADIUS_M * e / (1 + u), 2 * MOON_RADIUS_M * n / (1 + u), r - MOON_RADIUS_M

    def direction_enu(self, origin: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Unit vector from origin to target (body-fixed) in the site's ENU basis."""
        d = np.asarray(target, dtype=float).reshape(3) - np.asarray(origin).reshape(3)
        return self.basis @ (d / np.linalg.norm(d))
