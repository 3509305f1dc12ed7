"""Circular polar orbits and roll/pitch/yaw pointing of the OHRC sensor.

Frames: J2000 for the orbit; the Moon body-fixed frame for sites (``moon.body_rotation``).
The nominal sensor frame at a time has +Z to nadir, +Y along the orbit normal (r x v) and
+X = Y x Z against the velocity, as in the real OHRC ISD (samples run along the orbit
normal, so images are not mirrored). Pointing angles, as in OHRC labels: positive pitch
looks ahead along the velocity, positive roll towards the orbit normal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from pipeline.constants import GM_MOON_M3_S2, MOON_RADIUS_M
from pipeline.errors import OhrcError
from pipeline.geometry.geodesy import lonlat_to_xyz
from pipeline.synthetic.moon import body_rotation


@dataclass(frozen=True)
class CircularOrbit:
    """r(t) = a (cos u p + sin u q), u = n (t - epoch): fixed in J2000, metres and seconds."""

    radius_m: float
    epoch: float
    p: np.ndarray  # unit position at epoch, J2000
    q: np.ndarray  # unit velocity direction at epoch, J2000

    @property
    def mean_motion(self) -> float:
        """Angular rate, rad/s."""
        return float(np.sqrt(GM_MOON_M3_S2 / self.radius_m**3))

    @property
    def period_s(self) -> float:
        return 2 * np.pi / self.mean_motion

    def state(self, et: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Position (N, 3) m and velocity (N, 3) m/s in J2000."""
        u = self.mean_motion * (np.atleast_1d(np.asarray(et, dtype=float)) - self.epoch)
        c, s = np.cos(u)[:, None], np.sin(u)[:, None]
        position = self.radius_m * (c * self.p + s * self.q)
        velocity = self.radius_m * self.mean_motion * (-s * self.p + c * self.q)
        return position, velocity


def polar_orbit_over(
    lon_deg: float, lat_deg: float, altitude_m: float, epoch: float, ascending: bool
) -> CircularOrbit:
    """The polar orbit (plane through the Moon's pole at ``epoch``) whose spacecraft is
    above body-fixed (lon, lat) at ``epoch``, moving north if ``ascending``."""
    if altitude_m <= 0:
        raise OhrcError(f"orbit altitude must be positive, got {altitude_m} m")
    to_body = body_rotation(epoch)
    above = to_body.inv().apply(lonlat_to_xyz(lon_deg, lat_deg, 0.0, 1.0))[0]
    pole = to_body.inv().apply([0.0, 0.0, 1.0])[0]
    north = pole - (pole @ above) * above
    north /= np.linalg.norm(north)
    return CircularOrbit(MOON_RADIUS_M + altitude_m, epoch, above, north if ascending else -north)


def orbital_axes(position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """Nominal sensor axes (N, 3, 3) as matrix columns x, y, z (J2000): x = -v, y = r x v,
    z = nadir."""
    z = -position / np.linalg.norm(position, axis=-1, keepdims=True)
    y = np.cross(position, velocity)
    y /= np.linalg.norm(y, axis=-1, keepdims=True)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def pointing_rotation(roll_deg: float, pitch_deg: float, yaw_deg: float) -> Rotation:
    """Sensor attitude relative to the nominal axes (roll, then pitch, then yaw)."""
    return (
        Rotation.from_euler("x", -roll_deg, degrees=True)
        * Rotation.from_euler("y", -pitch_deg, degrees=True)
        * Rotation.from_euler("z", yaw_deg, degrees=True)
    )


def sensor_to_j2000(
    orbit: CircularOrbit, et: np.ndarray, roll_deg: float, pitch_deg: float, yaw_deg: float
) -> Rotation:
    """Rotation taking sensor-frame vectors to J2000 at times ``et``."""
    position, velocity = orbit.state(et)
    nominal = Rotation.from_matrix(orbital_axes(position, velocity))
    return nominal * pointing_rotation(roll_deg, pitch_deg, yaw_deg)


def look_angles(orbit: CircularOrbit, et: float, site_body: np.ndarray) -> tuple[float, float]:
    """(roll, pitch) in degrees that point the boresight at a body-fixed site at ``et``."""
    position, velocity = orbit.state(et)
    site = body_rotation(et).inv().apply(site_body)
    look = (site - position)[0]
    look /= np.linalg.norm(look)
    x, y, z = orbital_axes(position, velocity)[0].T
    pitch = np.degrees(np.arcsin(-look @ x))
    roll = np.degrees(np.arctan2(look @ y, look @ z))
    return float(roll), float(pitch)


def aim(
    orbit: CircularOrbit, pass_time: float, site_body: np.ndarray, pitch_deg: float
) -> tuple[float, float]:
    """Time near ``pass_time`` when the site is seen at ``pitch_deg``, and the roll then.

    Raises OhrcError when no time within a quarter orbit sees the site at that pitch.
    """
    window = 0.05 * orbit.period_s

    def pitch_error(t: float) -> float:
        return look_angles(orbit, t, site_body)[1] - pitch_deg

    lo, hi = pass_time - window, pass_time + window
    if pitch_error(lo) * pitch_error(hi) > 0:
        raise OhrcError(f"the site is never seen at pitch {pitch_deg} deg from this pass")
    t = brentq(pitch_error, lo, hi, xtol=1e-7)
    roll, _ = look_angles(orbit, t, site_body)
    return t, roll
