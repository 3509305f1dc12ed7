"""OHRC cameras from ISRO's orbit and attitude files (``pipeline.camera.oat_format``): no
ISIS, no spacecraft kernels (docs/cameras.md).

The readme gives neither the quaternions' component order nor their direction, so
``isd_from_oat`` reads them each of the four possible ways (``Convention``, one reading for
both quaternions) and keeps the reading the geometry confirms: the lunar-fixed quaternions
must match the IAU_MOON rotation of the planetary constants kernel, and the camera built
from the attitude must see the records' boresight points and the label's footprint corners.
The lunar-fixed check tells the readings apart by thousands of kilometres; the attitude alone
may not, since a rotation near a half-turn is almost its own inverse (the fixture image's
attitude turns by 176 degrees: its inverse reading is only 2.6 km off).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from pipeline.camera import quaternion as quat
from pipeline.camera.isd import KM, RotationTable, StateTable, parse_isd
from pipeline.camera.isd_build import (
    ImageTiming,
    assemble_isd,
    body_rotation,
    table_times,
    timing_from_label,
)
from pipeline.camera.linescan import LinescanCamera
from pipeline.camera.oat_format import OatRecords, check_coverage, read_oat
from pipeline.camera.spice_kernels import loaded
from pipeline.camera.sun import sun_states
from pipeline.constants import MOON_RADIUS_M
from pipeline.errors import CameraError
from pipeline.formats.label import ProductLabel
from pipeline.geometry.geodesy import lonlat_to_xyz

MISFIT_TOLERANCE_M = 1000.0
"""A quaternion reading is accepted when it puts the image within this distance (metres)."""
GROUND_HEIGHTS_M = (-12_000.0, 12_000.0)
"""Heights above the 1737.4 km sphere between which the lunar surface lies (metres)."""
_SENSOR_BORESIGHT = np.array([0.0, 0.0, 1.0])  # +Z of CH2_OHRC_ISIS


@dataclass(frozen=True)
class Convention:
    """One reading of four stored quaternion numbers: the scalar first or last, and whether
    the rotation takes J2000 vectors into the frame (``into_frame``) or frame vectors into
    J2000."""

    scalar_first: bool
    into_frame: bool

    @property
    def name(self) -> str:
        order = "scalar first" if self.scalar_first else "scalar last"
        return f"{order}, {'J2000 to frame' if self.into_frame else 'frame to J2000'}"

    def to_wxyz(self, stored: np.ndarray) -> np.ndarray:
        """Quaternions [w, x, y, z] of the rotation from J2000 into the frame."""
        q = np.asarray(stored, float)
        q = q if self.scalar_first else q[..., [3, 0, 1, 2]]
        q = q if self.into_frame else quat.conjugate(q)
        return q / np.linalg.norm(q, axis=-1, keepdims=True)

    def from_wxyz(self, q: np.ndarray) -> np.ndarray:
        """The four numbers this reading stores for J2000-to-frame quaternions [w, x, y, z]."""
        q = np.asarray(q, float)
        q = q if self.into_frame else quat.conjugate(q)
        return q if self.scalar_first else q[..., [1, 2, 3, 0]]


CONVENTIONS = tuple(Convention(first, into) for first in (True, False) for into in (True, False))


@dataclass(frozen=True)
class _Fit:
    """A camera built with one quaternion reading and its misfits (metres): the lunar-fixed
    rotation from IAU_MOON, the camera from the records' boresight points and from the
    label's corners (None when there are none to compare)."""

    isd: dict[str, Any]
    lunar_fixed_m: float
    boresight_m: float | None
    corners_m: float | None

    @property
    def misfit_m(self) -> float:
        """The largest misfit; infinite when only the lunar-fixed one could be measured."""
        figures = [m for m in (self.boresight_m, self.corners_m) if m is not None]
        return max(self.lunar_fixed_m, *figures) if figures else np.inf

    def figures(self) -> dict[str, float | None]:
        return {
            "lunar_fixed": self.lunar_fixed_m,
            "boresight": self.boresight_m,
            "corners": self.corners_m,
        }


# --- the camera -------------------------------------------------------------------------------


def isd_from_oat(
    label: ProductLabel,
    oat_path: str | Path,
    line_time: str = "label",
    tolerance_m: float = MISFIT_TOLERANCE_M,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The camera of one product from its orbit and attitude file: its ALE-format ISD (a
    JSON object) and a report.

    Tables as ALE writes them (``isd_build``): positions (cubic Hermite through the records'
    positions and velocities) and pointing (slerp of the attitude) at 101 times over the
    image, body rotation from the planetary constants kernel (IAU_MOON), the Sun from ERFA
    (``sun_states``). The quaternion reading is chosen as the module doc says; the report
    holds it, every candidate reading's misfits (metres), the record count and interval and
    the timing. CameraError when the records do not cover the image or no reading fits within
    ``tolerance_m``.
    """
    records = read_oat(oat_path)
    with loaded(()):
        timing = timing_from_label(label, line_time)
        interval = check_coverage(records, timing.start_et, timing.stop_et)
        positions = interpolate_states(records, table_times(timing))
        sun = sun_states(np.array([timing.start_et, timing.stop_et]))
        fits = {c: _fit(records, timing, label, c, positions, sun) for c in CONVENTIONS}
    best = min(fits, key=lambda c: fits[c].misfit_m)
    if fits[best].misfit_m > tolerance_m:
        raise CameraError(_refusal(records, fits, tolerance_m))
    in_image = (records.et >= timing.start_et) & (records.et <= timing.stop_et)
    report = {
        **timing.report(),
        "oat": str(records.path),
        "oath": (
            str(records.path.with_suffix(".oath")) if records.header and records.path else None
        ),
        "records": len(records),
        "records_in_image": int(in_image.sum()),
        "record_interval_s": round(interval, 6),
        "quaternion_convention": best.name,
        "misfit_m": fits[best].figures(),
        "candidates": {c.name: f.figures() for c, f in fits.items()},
        "tolerance_m": tolerance_m,
        "sun": "ERFA epv00 and moon98, light time and stellar aberration",
    }
    return fits[best].isd, report


def interpolate_states(records: OatRecords, times: np.ndarray) -> StateTable:
    """Positions (m) and velocities (m/s) at ``times`` (ephemeris s), J2000, Moon-centred:
    cubic Hermite through the records' positions with their velocities as slopes."""
    origin = records.et[0]
    spline = CubicHermiteSpline(
        records.et - origin, records.positions_m, records.velocities_m_s, axis=0
    )
    t = np.asarray(times, float) - origin
    return StateTable(np.asarray(times, float), spline(t), spline(t, 1))


def interpolate_pointing(
    records: OatRecords, convention: Convention, times: np.ndarray
) -> RotationTable:
    """J2000 -> CH2_ORBITER quaternions [w, x, y, z] at ``times`` (ephemeris s): slerp of the
    records' attitude read with ``convention``, signs continuous from a first one with w >= 0
    (USGSCSM interpolates the components)."""
    origin = records.et[0]
    slerp = quat.Slerp(records.et - origin, convention.to_wxyz(records.attitude))
    q = slerp(np.asarray(times, float) - origin)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    turns = np.sign(np.einsum("ij,ij->i", q[1:], q[:-1]))
    signs = np.cumprod(np.concatenate([[1.0 if q[0, 0] >= 0 else -1.0], turns]))
    return RotationTable(np.asarray(times, float), q * signs[:, None])


def lunar_misfit_m(records: OatRecords, convention: Convention) -> float:
    """Largest angle between the records' lunar-fixed rotation read with ``convention`` and
    J2000 -> IAU_MOON of the loaded planetary constants, as metres on the Moon's surface."""
    pck = body_rotation(records.et).quaternions
    turn = quat.to_rotvec(
        quat.multiply(quat.conjugate(pck), convention.to_wxyz(records.lunar_fixed))
    )
    return float(np.max(np.linalg.norm(turn, axis=1)) * MOON_RADIUS_M)


def _fit(
    records: OatRecords,
    timing: ImageTiming,
    label: ProductLabel,
    convention: Convention,
    positions: StateTable,
    sun: StateTable,
) -> _Fit:
    """Build the camera with one quaternion reading and measure it: its lunar-fixed rotation
    against IAU_MOON, its rays against the boresight points of the records within the image
    and against the label's footprint corners."""
    pointing = interpolate_pointing(records, convention, positions.times)
    isd = assemble_isd(timing, positions, pointing, sun)
    camera = LinescanCamera(parse_isd(isd))
    inside = (records.et >= timing.start_et) & (records.et <= timing.stop_et)
    boresight = None
    if np.any(inside):
        origin, sensor_to_body = camera.pose(records.et[inside] - timing.center_et)
        look = quat.rotate(sensor_to_body, _SENSOR_BORESIGHT)
        ground = lonlat_to_xyz(
            records.boresight_lon_deg[inside], records.boresight_lat_deg[inside], radius_m=1.0
        )
        boresight = float(np.max(ray_to_radial_line_m(origin, look, ground)))
    corners = None
    if label.corners is not None:
        lines = np.array([0.0, 0.0, timing.lines, timing.lines])
        samples = np.array([0.0, timing.samples, timing.samples, 0.0])
        origin, look = camera.look_vectors(lines, samples)
        ground = lonlat_to_xyz(
            np.array([c.lon for c in label.corners]),
            np.array([c.lat for c in label.corners]),
            radius_m=1.0,
        )
        corners = float(np.max(ray_to_radial_line_m(origin, look, ground)))
    return _Fit(isd, lunar_misfit_m(records, convention), boresight, corners)


def ray_to_radial_line_m(
    origins: np.ndarray,
    looks: np.ndarray,
    directions: np.ndarray,
    heights_m: tuple[float, float] = GROUND_HEIGHTS_M,
) -> np.ndarray:
    """Distance (m) between rays (origins m, unit looks, forward only) and the stretches of
    the lines through the Moon's centre along unit ``directions`` between two heights above
    the sphere.

    A latitude and longitude name every point of such a stretch, whatever the terrain's
    height there, so the distance measures a camera against a ground point without a surface
    model. It is the least of the distances on the faces of the (ray length, radius) domain
    and at the free minimum when that lies inside.
    """
    low, high = (MOON_RADIUS_M + h for h in heights_m)
    b = np.einsum("ij,ij->i", looks, directions)
    along_look = np.einsum("ij,ij->i", origins, looks)
    along_line = np.einsum("ij,ij->i", origins, directions)
    parallel = np.maximum(1.0 - b * b, 1e-12)
    s_free = (b * along_line - along_look) / parallel
    r_free = along_line + s_free * b
    inside = (s_free >= 0) & (r_free >= low) & (r_free <= high)
    candidates = [
        np.where(inside, _gap(origins, looks, directions, s_free, r_free), np.inf),
        _gap(origins, looks, directions, 0.0, np.clip(along_line, low, high)),
    ]
    for radius in (low, high):  # the ray's closest approach to each end of the stretch
        s = np.maximum(radius * b - along_look, 0.0)
        candidates.append(_gap(origins, looks, directions, s, radius))
    return np.min(candidates, axis=0)


def _gap(
    origins: np.ndarray,
    looks: np.ndarray,
    directions: np.ndarray,
    s: np.ndarray | float,
    radius: np.ndarray | float,
) -> np.ndarray:
    """|origin + s look - radius direction| (m), row by row."""
    s, radius = np.broadcast_to(s, len(origins)), np.broadcast_to(radius, len(origins))
    return np.linalg.norm(origins + s[:, None] * looks - radius[:, None] * directions, axis=1)


def _refusal(records: OatRecords, fits: dict[Convention, _Fit], tolerance_m: float) -> str:
    def km(value: float | None) -> str:
        return "-" if value is None else f"{value / KM:.3f} km"

    figures = "; ".join(
        f"{c.name}: lunar-fixed {km(f.lunar_fixed_m)}, boresight "
        f"{km(f.boresight_m)}, corners {km(f.corners_m)}"
        for c, f in fits.items()
    )
    return (
        f"{records.path}: no reading of the quaternions fits within {km(tolerance_m)} "
        f"(lunar-fixed against IAU_MOON, the camera against the records' boresight "
        f"points and the label's corners): {figures}"
    )
