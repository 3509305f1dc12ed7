"""Truth and supplied OHRC cameras (ISDs) of synthetic images.

The truth ISD is what renders the image; the supplied ISD, written next to the image as a
user would receive it, differs from the truth by the ephemeris and pointing errors of
``CameraErrors`` and lacks the attitude jitter. Frames as in ALE's OHRC ISDs: J2000
positions, J2000 -> spacecraft quaternions, a constant spacecraft -> sensor rotation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.camera import quaternion as quat
from pipeline.camera.isd import LINESCAN_MODEL, Isd, RotationTable, StateTable
from pipeline.constants import MOON_RADIUS_M
from pipeline.synthetic.moon import body_rotation, sun_position
from pipeline.synthetic.orbit import CircularOrbit, orbital_axes, pointing_rotation

FOCAL_LENGTH_MM = 2080.0
PIXEL_PITCH_MM = 0.0052
CRAFT_TO_SENSOR = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
"""The OHRC ISD's constant rotation: sensor +Z is the spacecraft's +X (the boresight)."""
TABLE_RECORDS = 101


@dataclass(frozen=True)
class Jitter:
    """Attitude jitter: per sensor axis, a sum of sinusoids (amplitude rad, frequency Hz)."""

    amplitude_rad: float = 0.5e-6
    frequencies_hz: tuple[float, ...] = (0.7, 2.3)
    phases: np.ndarray = field(default_factory=lambda: np.zeros((3, 2)))

    def rotvec(self, dt: np.ndarray) -> np.ndarray:
        """Rotation vectors (N, 3), sensor frame, at dt seconds from the image centre."""
        arg = 2 * np.pi * np.asarray(self.frequencies_hz)[None, None, :] * dt[:, None, None]
        return self.amplitude_rad * np.sin(arg + self.phases[None]).sum(axis=-1)


@dataclass(frozen=True)
class CameraErrors:
    """Errors of a supplied camera: position offset (m) in the orbital frame (along-track,
    cross-track, radial) and pointing offset (rad) and drift (rad/s) about sensor axes."""

    position_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pointing_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pointing_drift_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True)
class ImageGeometry:
    """One image's orbit, timing and pointing (angles in degrees, times ephemeris s)."""

    orbit: CircularOrbit
    center_time: float
    lines: int
    samples: int
    line_time_s: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float = 0.0

    @property
    def start_time(self) -> float:
        return self.center_time - 0.5 * self.lines * self.line_time_s

    @property
    def stop_time(self) -> float:
        return self.center_time + 0.5 * self.lines * self.line_time_s


def make_isd(
    geometry: ImageGeometry, jitter: Jitter | None = None, errors: CameraErrors | None = None
) -> Isd:
    """The ISD of an image: truth with ``jitter``, or supplied with ``errors``."""
    g = geometry
    margin = 0.02 * (g.stop_time - g.start_time) + 4 * g.line_time_s
    times = np.linspace(g.start_time - margin, g.stop_time + margin, TABLE_RECORDS)
    position, velocity = g.orbit.state(times)
    axes = orbital_axes(position, velocity)  # columns: -v, orbit normal, nadir
    rotvec = np.zeros((len(times), 3))
    if jitter is not None:
        rotvec += jitter.rotvec(times - g.center_time)
    if errors is not None:
        rotvec += errors.pointing_rad + np.outer(times - g.center_time, errors.pointing_drift_rad_s)
        along, cross, radial = errors.position_m
        position = position - along * axes[:, :, 0] + cross * axes[:, :, 1] - radial * axes[:, :, 2]
    nominal = np.array([quat.from_matrix(m) for m in axes])
    attitude = quat.from_matrix(pointing_rotation(g.roll_deg, g.pitch_deg, g.yaw_deg).as_matrix())
    sensor_to_j2000 = quat.multiply(quat.multiply(nominal, attitude), quat.from_rotvec(rotvec))
    j2000_to_craft = quat.multiply(
        quat.conjugate(quat.from_matrix(CRAFT_TO_SENSOR)), quat.conjugate(sensor_to_j2000)
    )
    ends = times[[0, -1]]
    body = body_rotation(ends).as_quat()[:, [3, 0, 1, 2]]
    sun = sun_position(ends)
    pixels_per_mm = 1.0 / PIXEL_PITCH_MM
    return Isd(
        path=None,
        model_name=LINESCAN_MODEL,
        sensor_name="CH2_OHRC",
        image_lines=g.lines,
        image_samples=g.samples,
        line_scan_rate=np.array([[0.5, -0.5 * g.lines * g.line_time_s, g.line_time_s]]),
        starting_ephemeris_time=g.start_time,
        center_ephemeris_time=g.center_time,
        radius_m=MOON_RADIUS_M,
        focal_length_mm=FOCAL_LENGTH_MM,
        detector_center_line=0.5,
        detector_center_sample=0.5 * g.samples,
        focal2pixel_lines=np.array([0.0, pixels_per_mm, 0.0]),
        focal2pixel_samples=np.array([0.0, 0.0, pixels_per_mm]),
        starting_detector_line=0.0,
        starting_detector_sample=0.0,
        detector_line_summing=1.0,
        detector_sample_summing=1.0,
        radial_distortion=np.zeros(3),
        positions=StateTable(times, position, velocity),
        pointing=RotationTable(times, _positive_w(j2000_to_craft)),
        constant_rotation=CRAFT_TO_SENSOR.copy(),
        body_rotation=RotationTable(ends, _positive_w(body)),
        sun=StateTable(
            ends, sun, np.repeat(((sun[1] - sun[0]) / (ends[1] - ends[0]))[None], 2, axis=0)
        ),
    )


def _positive_w(q: np.ndarray) -> np.ndarray:
    """The same rotations with w >= 0 (a continuous, canonical sign for tables)."""
    return np.where(q[:, :1] < 0, -q, q)
