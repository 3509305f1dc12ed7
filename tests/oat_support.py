"""Orbit and attitude records of the fixture product, computed from the fixture's SPICE
kernels as ISRO's files hold them (shared by the OAT and download tests)."""

from __future__ import annotations

from datetime import datetime, timedelta

import numpy as np
import spiceypy

from pipeline.camera.oat import Convention
from pipeline.camera.oat_format import OatRecords, oat_records
from pipeline.camera.spice_kernels import loaded
from pipeline.geometry.geodesy import ray_sphere, xyz_to_lonlat
from pipeline.timeutil import utc_to_et
from tests.conftest import KERNELS

STEP = timedelta(milliseconds=512)
ORBIT = 27705  # five digits: it runs into the slant range
SCALAR_FIRST_INTO = Convention(scalar_first=True, into_frame=True)


def truth_records(start: datetime, stop: datetime, extra: int = 4) -> dict[str, np.ndarray | list]:
    """Record times (whole milliseconds, 512 ms apart, ``extra`` records beyond either end
    of [start, stop]) and the geometry at them, from the fixture kernels."""
    first = start.replace(microsecond=start.microsecond // 1000 * 1000) - extra * STEP
    count = int((stop - first) / STEP) + extra + 1
    utc = [first + k * STEP for k in range(count)]
    with loaded(sorted(KERNELS.iterdir())):
        rows = [_geometry(utc_to_et(u)) for u in utc]
    columns = {key: np.array([row[key] for row in rows]) for key in rows[0]}
    return {"utc": utc, **columns}


def _geometry(et: float) -> dict[str, np.ndarray]:
    """Spacecraft state (m, m/s, LT+S as ALE), rotations J2000 -> orbiter, IAU_MOON,
    IAU_EARTH ([w, x, y, z]) and the OHRC boresight's point on the sphere, at one time."""
    state = np.array(spiceypy.spkezr("CHANDRAYAAN-2", et, "J2000", "LT+S", "MOON")[0]) * 1000
    to_orbiter = np.array(spiceypy.pxform("J2000", "CH2_ORBITER", et))
    to_moon = np.array(spiceypy.pxform("J2000", "IAU_MOON", et))
    to_sensor = np.array(spiceypy.pxform("CH2_ORBITER", "CH2_OHRC_ISIS", et))
    position = to_moon @ state[:3]
    look = to_moon @ to_orbiter.T @ to_sensor.T @ np.array([0.0, 0.0, 1.0])
    ground = ray_sphere(position[None], look[None], 1737400.0)[0]
    lon, lat, height = xyz_to_lonlat(np.array([ground, position]))
    return {
        "positions_m": state[:3],
        "velocities_m_s": state[3:],
        "attitude": spiceypy.m2q(to_orbiter),
        "lunar_fixed": spiceypy.m2q(to_moon),
        "earth_fixed": spiceypy.m2q(spiceypy.pxform("J2000", "IAU_EARTH", et)),
        "boresight_lon_deg": lon[0],
        "boresight_lat_deg": lat[0],
        "subsatellite_lon_deg": lon[1],
        "subsatellite_lat_deg": lat[1],
        "altitude_m": height[1],
        "slant_range_m": np.linalg.norm(ground - position),
        "emission_deg": np.degrees(np.arccos(-look @ ground / 1737400.0)),
    }


def records_of(truth: dict, convention: Convention = SCALAR_FIRST_INTO, **changes) -> OatRecords:
    """OAT records of the truth, quaternions stored in ``convention``."""
    columns = {k: v for k, v in truth.items() if k != "utc"}
    for name in ("attitude", "lunar_fixed", "earth_fixed"):
        columns[name] = convention.from_wxyz(columns[name])
    columns["orbit"] = np.full(len(truth["utc"]), ORBIT)
    return oat_records(truth["utc"], **{**columns, **changes})
