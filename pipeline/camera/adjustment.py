"""Corrections that bundle adjustment estimates for one linescan camera.

All in the Moon body-fixed frame, as a linear function of time from the image's centre
ephemeris time: the spacecraft position moves by ``position_m + velocity_m_s * dt``, and
every look vector turns about the spacecraft by the small rotation vector
``rotation_rad + rotation_rate_rad_s * dt``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.camera import quaternion as quat


@dataclass(frozen=True, eq=False)
class Adjustment:
    """Position offset and drift (m, m/s), rotation and its rate (rad, rad/s), body-fixed."""

    position_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotation_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotation_rate_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))

    SIZE = 12
    """Length of the parameter vector: position, velocity, rotation, rotation rate."""

    def __post_init__(self) -> None:
        for name in ("position_m", "velocity_m_s", "rotation_rad", "rotation_rate_rad_s"):
            array = np.array(getattr(self, name), dtype=float).reshape(3)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @classmethod
    def from_vector(cls, vector: np.ndarray) -> Adjustment:
        """Build from the 12-vector [position(3), velocity(3), rotation(3), rate(3)]."""
        v = np.asarray(vector, dtype=float).reshape(cls.SIZE)
        return cls(v[0:3], v[3:6], v[6:9], v[9:12])

    def to_vector(self) -> np.ndarray:
        """The 12-vector of ``from_vector``."""
        return np.concatenate(
            [self.position_m, self.velocity_m_s, self.rotation_rad, self.rotation_rate_rad_s]
        )

    def position_offset(self, dt: np.ndarray) -> np.ndarray:
        """Position correction (N, 3) metres at times dt (s) from the centre time."""
        return self.position_m + np.asarray(dt)[:, None] * self.velocity_m_s

    def rotation(self, dt: np.ndarray) -> np.ndarray:
        """Look-vector correction (quaternions (N, 4)) at times dt (s) from the centre time."""
        return quat.from_rotvec(
            self.rotation_rad + np.asarray(dt)[:, None] * self.rotation_rate_rad_s
        )

    @property
    def is_identity(self) -> bool:
        return not np.any(self.to_vector())
