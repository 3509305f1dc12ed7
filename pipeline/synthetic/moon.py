"""Moon orientation and the Sun's direction for synthetic scenarios.

The orientation is the IAU model of the Moon's pole and prime meridian with its
nutation-precession terms (as in NAIF's pck00010); the Sun is the low-precision geocentric
solar position of the Astronomical Almanac (about 0.01 deg), used as seen from the Moon
(the Moon's 0.0026 AU
offset from the Earth is ignored). Both are written into the ISDs, so the synthetic truth
is self-consistent whatever their small departures from the real ephemerides.
Times are ephemeris seconds past J2000 (TDB); positions metres, frame J2000.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

AU_M = 1.495978707e11
DAY_S = 86400.0
ROTATION_RATE_DEG_DAY = 13.17635815
"""Sidereal rotation of the prime meridian (IAU 2015), degrees per day."""


# Nutation-precession angles E1..E13 (deg): constant and rate per day.
_NUT_ANGLES = np.array(
    [
        (125.045, -0.0529921),
        (250.089, -0.1059842),
        (260.008, 13.0120009),
        (176.625, 13.3407154),
        (357.529, 0.9856003),
        (311.589, 26.4057084),
        (134.963, 13.0649930),
        (276.617, 0.3287146),
        (34.226, 1.7484877),
        (15.134, -0.1589763),
        (119.743, 0.0036096),
        (239.961, 0.1643573),
        (25.053, 12.9590088),
    ]
)
_NUT_RA = np.array(
    [-3.8787, -0.1204, 0.0700, -0.0172, 0.0, 0.0072, 0.0, 0.0, 0.0, -0.0052, 0.0, 0.0, 0.0043]
)
_NUT_DEC = np.array(
    [1.5419, 0.0239, -0.0278, 0.0068, 0.0, -0.0029, 0.0009, 0.0, 0.0, 0.0008, 0.0, 0.0, -0.0009]
)
_NUT_PM = np.array(
    [
        3.5610,
        0.1208,
        -0.0642,
        0.0158,
        0.0252,
        -0.0066,
        -0.0047,
        -0.0046,
        0.0028,
        0.0052,
        0.0040,
        0.0019,
        -0.0044,
    ]
)


def body_rotation(et: ArrayLike) -> Rotation:
    """Rotation from J2000 into the Moon body-fixed frame at ephemeris times ``et``."""
    et = np.atleast_1d(np.asarray(et, dtype=float))
    d = et / DAY_S
    t = d / 36525.0
    e = np.radians(_NUT_ANGLES[:, 0] + _NUT_ANGLES[:, 1] * d[:, None])
    ra = 269.9949 + 0.0031 * t + np.sin(e) @ _NUT_RA
    dec = 66.5392 + 0.0130 * t + np.cos(e) @ _NUT_DEC
    w = 38.3213 + ROTATION_RATE_DEG_DAY * d - 1.4e-12 * d**2 + np.sin(e) @ _NUT_PM
    angles = np.stack([90.0 + ra, 90.0 - dec, w], axis=-1)
    # Body frame = R3(W) R1(90 - dec) R3(90 + ra) applied to J2000 vectors (frame rotations).
    return Rotation.from_euler("ZXZ", angles, degrees=True).inv()


def sun_position(et: ArrayLike) -> np.ndarray:
    """Sun position (N, 3) metres in J2000, as seen from the Moon's centre."""
    n = np.atleast_1d(np.asarray(et, dtype=float)) / DAY_S
    mean_longitude = np.radians(280.460 + 0.9856474 * n)
    anomaly = np.radians(357.528 + 0.9856003 * n)
    longitude = mean_longitude + np.radians(1.915 * np.sin(anomaly) + 0.020 * np.sin(2 * anomaly))
    obliquity = np.radians(23.439 - 4e-7 * n)
    distance = AU_M * (1.00014 - 0.01671 * np.cos(anomaly) - 0.00014 * np.cos(2 * anomaly))
    return distance[:, None] * np.stack(
        [
            np.cos(longitude),
            np.cos(obliquity) * np.sin(longitude),
            np.sin(obliquity) * np.sin(longitude),
        ],
        axis=-1,
    )
