"""The USGSCSM linescan camera model (``UsgsAstroLsSensorModel``), vectorised with numpy.

Conventions (CSM): image coordinates are (line, sample) with the centre of the first pixel
at (0.5, 0.5); the first line's exposure starts at the ISD's ``starting_ephemeris_time``.
Ground points are Moon body-fixed Cartesian metres. Times are seconds from the ISD's
``center_ephemeris_time`` (TDB): absolute ephemeris times (~8e8 s) carry only ~1e-7 s of
float64 resolution, a thousandth of a line, so the model never computes with them.

One deliberate difference from USGSCSM: the look direction depends on the sample only (the
detector is one line, at the focal-plane position of the detector's centre line) and time
runs continuously with the line. USGSCSM also moves the focal-plane line coordinate with the
fractional line, which makes the model jump at every integer line; at pixel centres the two
agree exactly.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from pipeline.camera import quaternion as quat
from pipeline.camera.adjustment import Adjustment
from pipeline.camera.interp import lagrange
from pipeline.camera.isd import Isd
from pipeline.camera.surface import DemSurface
from pipeline.errors import GeometryError
from pipeline.geometry.geodesy import ray_sphere

_VELOCITY_STEP_S = 0.5  # central-difference step for the body rotation's rate
_LINE_TOLERANCE = 1e-7  # ground_to_image convergence, pixels
_MAX_ITERATIONS = 30


class LinescanCamera:
    """Image <-> ground geometry of one linescan image described by an ISD."""

    def __init__(self, isd: Isd, adjustment: Adjustment | None = None) -> None:
        self.isd = isd
        self.adjustment = adjustment or Adjustment()
        self._rate = isd.line_scan_rate
        self._focal_matrix = np.array([isd.focal2pixel_lines[1:], isd.focal2pixel_samples[1:]])
        self._pixel_matrix = np.linalg.inv(self._focal_matrix)
        self._detector_line = 0.5 * isd.detector_line_summing + isd.starting_detector_line
        tc = isd.center_ephemeris_time
        self._position_times = isd.positions.times - tc
        self._sun_times = isd.sun.times - tc
        self._body = quat.Slerp(isd.body_rotation.times - tc, isd.body_rotation.quaternions)
        self._pointing = quat.Slerp(isd.pointing.times - tc, isd.pointing.quaternions)
        self._craft_to_sensor = quat.from_matrix(isd.constant_rotation)

    @property
    def lines(self) -> int:
        return self.isd.image_lines

    @property
    def samples(self) -> int:
        return self.isd.image_samples

    def with_adjustment(self, adjustment: Adjustment) -> LinescanCamera:
        """The same camera with other bundle-adjustment corrections."""
        return LinescanCamera(self.isd, adjustment)

    # --- time -----------------------------------------------------------------------
    def time(self, line: ArrayLike) -> np.ndarray:
        """Time (s from the centre ephemeris time) at which image line ``line`` (CSM,
        continuous) is exposed."""
        line = np.asarray(line, dtype=float)
        starts = self._rate[:, 0]
        i = np.clip(np.searchsorted(starts, line, side="right") - 1, 0, len(starts) - 1)
        return self._rate[i, 1] + self._rate[i, 2] * (line - starts[i] + 0.5)

    def line_at_time(self, t: ArrayLike) -> np.ndarray:
        """Inverse of ``time``: the continuous image line exposed at time ``t`` (s from centre)."""
        rel = np.asarray(t, dtype=float)
        first = self._rate[:, 1] + self._rate[:, 2] * 0.5  # time of each segment's start line
        i = np.clip(np.searchsorted(first, rel, side="right") - 1, 0, len(first) - 1)
        return self._rate[i, 0] + (rel - first[i]) / self._rate[i, 2]

    # --- spacecraft state -------------------------------------------------------------
    def body_rotation(self, t: ArrayLike) -> np.ndarray:
        """Quaternions (N, 4) of the rotation from J2000 into the Moon body-fixed frame at
        ``t`` (s from centre)."""
        return self._body(np.atleast_1d(t))

    def position_velocity(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Spacecraft position (N, 3) m and velocity (N, 3) m/s, body-fixed, adjusted,
        at ``t`` (s from centre)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        table, times, h = self.isd.positions, self._position_times, _VELOCITY_STEP_S
        pos = lagrange(times, table.positions, t)
        if table.velocities is not None:
            vel = lagrange(times, table.velocities, t)
        else:
            vel = (
                lagrange(times, table.positions, t + h) - lagrange(times, table.positions, t - h)
            ) / (2 * h)
        rot_rate = (
            quat.rotate(self.body_rotation(t + h), pos)
            - quat.rotate(self.body_rotation(t - h), pos)
        ) / (2 * h)
        rot = self.body_rotation(t)
        body_pos = quat.rotate(rot, pos) + self.adjustment.position_offset(t)
        body_vel = quat.rotate(rot, vel) + rot_rate + self.adjustment.velocity_m_s
        return body_pos, body_vel

    def sun_position(self, t: ArrayLike) -> np.ndarray:
        """Sun position (N, 3) m, body-fixed, Moon-centred, at ``t`` (s from centre)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        sun = lagrange(self._sun_times, self.isd.sun.positions, t)
        return quat.rotate(self.body_rotation(t), sun)

    def pose(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Spacecraft position (N, 3) m, body-fixed, and quaternions (N, 4) taking sensor
        vectors to body-fixed ones, at ``t`` (s from centre); adjustment included."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        body = self.body_rotation(t)
        position = quat.rotate(
            body, lagrange(self._position_times, self.isd.positions.positions, t)
        )
        j2000_to_sensor = quat.multiply(self._craft_to_sensor, self._pointing(t))
        sensor_to_body = quat.multiply(body, quat.conjugate(j2000_to_sensor))
        if self.adjustment.is_identity:
            return position, sensor_to_body
        return (
            position + self.adjustment.position_offset(t),
            quat.multiply(self.adjustment.rotation(t), sensor_to_body),
        )

    # --- focal plane --------------------------------------------------------------------
    def _focal_plane(self, sample: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Undistorted focal-plane (x, y) mm of detector samples on the detector line."""
        isd = self.isd
        det_sample = sample * isd.detector_sample_summing + isd.starting_detector_sample
        t1 = np.full_like(
            det_sample, self._detector_line - isd.detector_center_line - isd.focal2pixel_lines[0]
        )
        t2 = det_sample - isd.detector_center_sample - isd.focal2pixel_samples[0]
        x, y = np.einsum("ij,j...->i...", self._pixel_matrix, np.stack([t1, t2]))
        return self._undistort(x, y)

    def _radial_factor(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        k0, k1, k2 = self.isd.radial_distortion
        r2 = x * x + y * y
        return k0 + r2 * (k1 + r2 * k2)

    def _undistort(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Observed (distorted) to ideal focal-plane mm, by the radial model of the ISD."""
        f = self._radial_factor(x, y)
        return x - f * x, y - f * y

    def _distort(self, xp: np.ndarray, yp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ideal to observed focal-plane mm (fixed-point inverse of ``_undistort``)."""
        x, y = xp, yp
        if np.any(self.isd.radial_distortion):
            for _ in range(20):
                f = self._radial_factor(x, y)
                x, y = xp / (1.0 - f), yp / (1.0 - f)
        return x, y

    # --- image to ground ---------------------------------------------------------------
    def look_vectors(self, line: ArrayLike, sample: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Spacecraft positions (N, 3) m and unit look vectors (N, 3), body-fixed."""
        line, sample = np.broadcast_arrays(
            np.atleast_1d(np.asarray(line, dtype=float)),
            np.atleast_1d(np.asarray(sample, dtype=float)),
        )
        position, sensor_to_body = self._poses_at_lines(line.ravel())
        return position, quat.rotate(sensor_to_body, self.sensor_looks(sample.ravel()))

    def _poses_at_lines(self, line: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``pose`` at image lines. For many points on few lines (dense matching), the pose
        is computed at the integer lines they span and interpolated linearly (position) and
        by normalised linear quaternion interpolation: over one line (~0.2 ms) both differ
        from the full model by far less than 1e-6 m and 1e-9 rad."""
        first, last = np.floor(np.min(line)), np.floor(np.max(line)) + 1
        if line.size < 64 or last - first + 1 > line.size / 4:
            return self.pose(self.time(line))
        positions, rotations = self.pose(self.time(np.arange(first, last + 1)))
        index = (np.floor(line) - first).astype(int)
        f = (line - np.floor(line))[:, None]
        q0, q1 = rotations[index], rotations[index + 1]
        q1 = np.where(np.sum(q0 * q1, axis=1, keepdims=True) < 0, -q1, q1)
        q = q0 * (1 - f) + q1 * f
        return (
            positions[index] * (1 - f) + positions[index + 1] * f,
            q / np.linalg.norm(q, axis=1, keepdims=True),
        )

    def sensor_looks(self, sample: ArrayLike) -> np.ndarray:
        """Unit look vectors (N, 3) of detector samples in the sensor frame (+Z boresight)."""
        x, y = self._focal_plane(np.asarray(sample, dtype=float))
        look = np.stack([x, y, np.full_like(x, self.isd.focal_length_mm)], axis=-1)
        return look / np.linalg.norm(look, axis=-1, keepdims=True)

    def image_to_ground(
        self, line: ArrayLike, sample: ArrayLike, height_m: ArrayLike = 0.0
    ) -> np.ndarray:
        """Ground points (N, 3) body-fixed m where pixels' rays meet the sphere of radius
        R + height; NaN where a ray misses it."""
        position, look = self.look_vectors(line, sample)
        return ray_sphere(position, look, self.isd.radius_m + np.ravel(height_m))

    def image_to_ground_dem(
        self, line: ArrayLike, sample: ArrayLike, dem: DemSurface
    ) -> np.ndarray:
        """Ground points (N, 3) body-fixed m where pixels' rays first meet the DEM; NaN
        where a ray meets no valid DEM cell."""
        position, look = self.look_vectors(line, sample)
        return dem.intersect(position, look)

    # --- ground to image ---------------------------------------------------------------
    def _detector_residual(
        self, line: np.ndarray, ground: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Along-track offset (detector lines) of ground points from the detector at
        image line ``line``, and the sample at which they would be seen then."""
        position, sensor_to_body = self.pose(self.time(line))
        return self._project(quat.rotate(quat.conjugate(sensor_to_body), ground - position))

    def _project(self, look: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Along-track offset (detector lines) from the detector and image sample of
        sensor-frame vectors (N, 3); NaN offset behind the camera."""
        with np.errstate(divide="ignore", invalid="ignore"):
            xp = self.isd.focal_length_mm * look[:, 0] / look[:, 2]
            yp = self.isd.focal_length_mm * look[:, 1] / look[:, 2]
        x, y = self._distort(xp, yp)
        centred_line, centred_sample = (
            self._focal_matrix @ np.stack([x, y])
            + np.array([self.isd.focal2pixel_lines[0], self.isd.focal2pixel_samples[0]])[:, None]
        )
        isd = self.isd
        det_line = centred_line + isd.detector_center_line
        det_sample = centred_sample + isd.detector_center_sample
        sample = (det_sample - isd.starting_detector_sample) / isd.detector_sample_summing
        residual = np.where(look[:, 2] > 0, det_line - self._detector_line, np.nan)
        return residual, sample

    def _projection_partials(self, look: np.ndarray) -> np.ndarray:
        """Derivatives (N, 2, 3) of ``_project``'s (offset, sample) by the sensor-frame
        vector (px per unit of the vector), distortion included: the distorted focal-plane
        point x solves U(x) = x (1 - F(|x|^2)) = x', so dx/dx' is the inverse of dU/dx."""
        f = self.isd.focal_length_mm
        z = look[:, 2]
        ideal = np.zeros((len(look), 2, 3))
        ideal[:, 0, 0] = ideal[:, 1, 1] = f / z
        ideal[:, :, 2] = -f * look[:, :2] / (z * z)[:, None]
        x, y = self._distort(f * look[:, 0] / z, f * look[:, 1] / z)
        _, k1, k2 = self.isd.radial_distortion
        r2 = x * x + y * y
        point = np.stack([x, y], axis=-1)
        slope = 2 * (k1 + 2 * k2 * r2)[:, None, None] * point[:, :, None] * point[:, None, :]
        undistort = (1 - self._radial_factor(x, y))[:, None, None] * np.eye(2) - slope
        to_pixels = np.diag([1.0, 1.0 / self.isd.detector_sample_summing]) @ self._focal_matrix
        return to_pixels @ np.linalg.solve(undistort, ideal)

    def image_partials(self, ground: np.ndarray, line: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Derivatives of the image (line, sample) of ground points (N, 3) body-fixed m
        seen at image lines ``line`` (their ``ground_to_image`` lines): by the ground point
        (N, 2, 3) px/m and by the adjustment's 12-vector (N, 2, 12: px per m, m/s, rad,
        rad/s). The line moves so that the point stays on the detector: d line = -(d offset
        at a fixed line) / (d offset / d line). A change dv of the correction's rotation
        vector v turns the look vectors by J(v) dv (``quaternion.rotvec_jacobian``)."""
        t = self.time(line)
        position, sensor_to_body = self.pose(t)
        to_sensor = quat.to_matrix(quat.conjugate(sensor_to_body))
        reach = ground - position
        fixed = self._projection_partials(np.einsum("nij,nj->ni", to_sensor, reach))
        by_ground = fixed @ to_sensor
        ahead = [self._detector_residual(line + h, ground) for h in (0.5, -0.5)]
        along = np.stack([ahead[0][0] - ahead[1][0], ahead[0][1] - ahead[1][1]], axis=-1)
        adjustment = self.adjustment
        turn = adjustment.rotation_rad + t[:, None] * adjustment.rotation_rate_rad_s
        by_rotation = by_ground @ quat.skew(reach) @ quat.rotvec_jacobian(turn)
        dt = t[:, None, None]
        by_adjustment = np.concatenate(
            [-by_ground, -dt * by_ground, by_rotation, dt * by_rotation], axis=2
        )

        def follow(partial: np.ndarray) -> np.ndarray:
            moved = -partial[:, :1] / along[:, :1, None]
            return np.concatenate([moved, partial[:, 1:] + along[:, 1:, None] * moved], axis=1)

        return follow(by_ground), follow(by_adjustment)

    def ground_to_image(
        self, ground: ArrayLike, initial_line: ArrayLike | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Image (line, sample) of body-fixed ground points (N, 3) m, to 1e-7 px.

        Solves for the line whose exposure sees the point on the detector (chord
        iterations on the along-track residual), from ``initial_line`` when known (e.g. an
        observed line: then one or two iterations suffice). Raises GeometryError for points
        the camera never sees in front of it.
        """
        ground = np.atleast_2d(np.asarray(ground, dtype=float))
        line = (
            np.full(len(ground), 0.5 * self.lines)
            if initial_line is None
            else np.array(initial_line, dtype=float)
        )
        # Chord iterations: the along-track residual's slope (detector lines per image
        # line) is measured once per point, then reused; it barely changes along a strip.
        r0, _ = self._detector_residual(line, ground)
        r1, _ = self._detector_residual(line + 1.0, ground)
        slope = r1 - r0
        active = np.flatnonzero(np.isfinite(r0) & np.isfinite(slope) & (slope != 0))
        residual = r0[active]
        for _ in range(_MAX_ITERATIONS):
            delta = -residual / slope[active]
            line[active] += delta
            keep = np.abs(delta) >= _LINE_TOLERANCE
            active = active[keep]
            if active.size == 0:
                break
            residual, _ = self._detector_residual(line[active], ground[active])
            finite = np.isfinite(residual)
            active, residual = active[finite], residual[finite]
        residual, sample = self._detector_residual(line, ground)
        bad = ~(np.abs(residual) < 1e-3)
        if np.any(bad):
            raise GeometryError(
                f"{int(bad.sum())} of {len(ground)} ground points are not "
                f"seen by the camera (first: {ground[bad][0].round(1)} m)"
            )
        return line, sample

    # --- derived geometry ---------------------------------------------------------------
    def footprint(self, height_m: float = 0.0) -> np.ndarray:
        """Ground corners (4, 3) m of the image's outer pixel edges at a height above the
        sphere, in the order upper-left, upper-right, lower-right, lower-left."""
        lines = np.array([0.0, 0.0, self.lines, self.lines])
        samples = np.array([0.0, self.samples, self.samples, 0.0])
        return self.image_to_ground(lines, samples, height_m)
