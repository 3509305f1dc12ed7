"""Load and validate a CSM linescan ISD (``USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL``) as ALE writes it.

Frames and units as read from the file (see the fixtures' README): positions and velocities
in km and km/s, Moon-centred, J2000; ``instrument_pointing`` quaternions [w, x, y, z] rotate
J2000 vectors into the spacecraft frame, and ``constant_rotation`` (row-major 3x3) rotates
spacecraft vectors into the sensor frame; ``body_rotation`` quaternions rotate J2000 vectors
into the Moon body-fixed frame. Everything is converted here to metres and seconds.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import CameraError
from pipeline.formats.label import ProductLabel
from pipeline.timeutil import utc_to_et

LINESCAN_MODEL = "USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL"
KM = 1000.0


@dataclass(frozen=True)
class StateTable:
    """Positions (m) and velocities (m/s) at ephemeris times (s), frame J2000, Moon-centred."""

    times: np.ndarray  # (n,)
    positions: np.ndarray  # (n, 3)
    velocities: np.ndarray | None  # (n, 3) or None when the ISD has none


@dataclass(frozen=True)
class RotationTable:
    """Quaternions [w, x, y, z] of the rotation from J2000 into a frame, at ephemeris times."""

    times: np.ndarray  # (n,)
    quaternions: np.ndarray  # (n, 4), unit norm
    angular_velocities: np.ndarray | None = None  # (n, 3) rad/s, J2000 axes, when given


@dataclass(frozen=True)
class Isd:
    """A validated linescan ISD, in SI units (metres, seconds, millimetres on the focal plane)."""

    path: Path | None
    model_name: str
    sensor_name: str
    image_lines: int
    image_samples: int
    line_scan_rate: np.ndarray  # (k, 3): start line, time from centre ET (s), seconds per line
    starting_ephemeris_time: float
    center_ephemeris_time: float
    radius_m: float  # the ISD's body is a sphere of this radius
    focal_length_mm: float
    detector_center_line: float
    detector_center_sample: float
    focal2pixel_lines: np.ndarray  # (3,)
    focal2pixel_samples: np.ndarray  # (3,)
    starting_detector_line: float
    starting_detector_sample: float
    detector_line_summing: float
    detector_sample_summing: float
    radial_distortion: np.ndarray  # (3,) k0, k1, k2 of the radial model, mm-based
    positions: StateTable
    pointing: RotationTable
    constant_rotation: np.ndarray  # (3, 3) spacecraft -> sensor
    body_rotation: RotationTable
    sun: StateTable
    naif_keywords: dict[str, Any] | None = None  # the kernel pool keywords ALE copies, as read


def load_isd(path: str | Path) -> Isd:
    """Read an ISD JSON file; raise CameraError naming the file and the problem."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except FileNotFoundError:
        raise CameraError(f"{path}: camera file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CameraError(f"{path}: not a readable JSON ISD ({exc})") from None
    if not isinstance(raw, dict):
        raise CameraError(f"{path}: an ISD is a JSON object, found {type(raw).__name__}")
    try:
        return parse_isd(raw, path)
    except CameraError as exc:
        raise CameraError(f"{path}: {exc}") from None


def parse_isd(raw: dict[str, Any], path: Path | None = None) -> Isd:
    """Validate an ISD already decoded from JSON (see ``load_isd``)."""
    model = _get(raw, "name_model")
    if model != LINESCAN_MODEL:
        raise CameraError(f"name_model is {model!r}; only {LINESCAN_MODEL} is supported")
    radii = _get(raw, "radii")
    a, b = (_number(radii, k) for k in ("semimajor", "semiminor"))
    scale = {"km": KM, "m": 1.0}.get(str(radii.get("unit", "km")).lower())
    if scale is None or not math.isclose(a, b, rel_tol=1e-9):
        raise CameraError(f"radii must be a sphere in km or m, found {radii}")
    detector_center = _get(raw, "detector_center")
    distortion = _get(raw, "optical_distortion")
    if not isinstance(distortion, dict) or set(distortion) != {"radial"}:
        models = sorted(distortion) if isinstance(distortion, dict) else distortion
        raise CameraError(f"optical_distortion {models!r} is not supported (radial only)")
    isd = Isd(
        path=path,
        model_name=model,
        sensor_name=str(raw.get("name_sensor", "")),
        image_lines=_count(raw, "image_lines"),
        image_samples=_count(raw, "image_samples"),
        line_scan_rate=_array(raw, "line_scan_rate", (-1, 3)),
        starting_ephemeris_time=_number(raw, "starting_ephemeris_time"),
        center_ephemeris_time=_number(raw, "center_ephemeris_time"),
        radius_m=a * scale,
        focal_length_mm=_number(_get(raw, "focal_length_model"), "focal_length"),
        detector_center_line=_number(detector_center, "line"),
        detector_center_sample=_number(detector_center, "sample"),
        focal2pixel_lines=_array(raw, "focal2pixel_lines", (3,)),
        focal2pixel_samples=_array(raw, "focal2pixel_samples", (3,)),
        starting_detector_line=_number(raw, "starting_detector_line"),
        starting_detector_sample=_number(raw, "starting_detector_sample"),
        detector_line_summing=_number(raw, "detector_line_summing"),
        detector_sample_summing=_number(raw, "detector_sample_summing"),
        radial_distortion=_array(distortion["radial"], "coefficients", (3,)),
        positions=_state_table(_get(raw, "instrument_position"), "instrument_position"),
        pointing=_rotation_table(_get(raw, "instrument_pointing"), "instrument_pointing"),
        constant_rotation=_array(raw["instrument_pointing"], "constant_rotation", (3, 3)),
        body_rotation=_rotation_table(_get(raw, "body_rotation"), "body_rotation"),
        sun=_state_table(_get(raw, "sun_position"), "sun_position"),
        naif_keywords=_keywords(raw),
    )
    _check_geometry(isd)
    return isd


def check_isd_matches_label(isd: Isd, label: ProductLabel, tolerance_s: float = 0.5) -> None:
    """Raise CameraError when the ISD describes another image than the label.

    The ISD's first-line time must agree with the label's start time (converted to
    ephemeris time) within ``tolerance_s``, and both must describe the same image size.
    """
    label_et = utc_to_et(label.start_utc)
    gap = isd.starting_ephemeris_time - label_et
    if abs(gap) > tolerance_s:
        raise CameraError(
            f"camera starts {gap:+.3f} s from the label's start time "
            f"{label.start_utc.isoformat()}: it belongs to another image"
        )
    if (isd.image_lines, isd.image_samples) != (label.lines, label.samples):
        raise CameraError(
            f"camera describes {isd.image_lines} lines x {isd.image_samples} samples, "
            f"the label {label.lines} x {label.samples}: it belongs to another image or a crop"
        )


def find_isd(label: ProductLabel) -> Path | None:
    """The camera file next to the label: ``<id>.json`` or ``<id>_isd.json``, where id is the
    label's file stem or the product id."""
    folder = label.label_path.parent
    stems = dict.fromkeys((label.label_path.stem, label.product_id))
    candidates = (folder / f"{stem}{suffix}" for stem in stems for suffix in (".json", "_isd.json"))
    return next((path for path in candidates if path.is_file()), None)


def _get(obj: dict[str, Any], key: str) -> Any:
    if not isinstance(obj, dict) or key not in obj:
        raise CameraError(f"missing key {key!r}")
    return obj[key]


def _number(obj: dict[str, Any], key: str) -> float:
    value = _get(obj, key)
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(_as_float(value))
    ):
        raise CameraError(f"{key} must be a finite number, found {value!r:.40}")
    return float(value)


def _as_float(value: int | float) -> float:
    """The number as a float; infinite when it is past the float range (a huge integer)."""
    try:
        return float(value)
    except OverflowError:
        return math.inf


def _count(obj: dict[str, Any], key: str) -> int:
    value = _number(obj, key)
    if value < 1 or value != int(value):
        raise CameraError(f"{key} must be a positive whole number, found {value!r}")
    return int(value)


def _array(obj: dict[str, Any], key: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        values = np.asarray(_get(obj, key), dtype=float).reshape(shape)
    except (TypeError, ValueError, OverflowError):
        raise CameraError(f"{key} must be numbers of shape {shape}") from None
    if not np.all(np.isfinite(values)):
        raise CameraError(f"{key} holds NaN or infinite values")
    return values


def _times(table: dict[str, Any], name: str, count: int) -> np.ndarray:
    times = _array(table, "ephemeris_times", (-1,))
    if times.size != count:
        raise CameraError(f"{name}: {times.size} ephemeris_times for {count} records")
    if times.size > 1 and np.any(np.diff(times) <= 0):
        raise CameraError(f"{name}: ephemeris_times must increase strictly")
    return times


def _state_table(table: dict[str, Any], name: str) -> StateTable:
    positions = _array(table, "positions", (-1, 3)) * KM
    velocities = table.get("velocities")
    if velocities is not None:
        velocities = _array(table, "velocities", (-1, 3)) * KM
        if velocities.shape != positions.shape:
            raise CameraError(f"{name}: velocities and positions differ in count")
    return StateTable(_times(table, name, len(positions)), positions, velocities)


def _rotation_table(table: dict[str, Any], name: str) -> RotationTable:
    quaternions = _array(table, "quaternions", (-1, 4))
    norms = np.linalg.norm(quaternions, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-6):
        raise CameraError(f"{name}: quaternions are not of unit norm")
    rates = table.get("angular_velocities")
    if rates is not None:
        rates = _array(table, "angular_velocities", (-1, 3))
        if len(rates) != len(quaternions):
            raise CameraError(f"{name}: angular_velocities and quaternions differ in count")
    return RotationTable(_times(table, name, len(quaternions)), quaternions / norms[:, None], rates)


def _keywords(raw: dict[str, Any]) -> dict[str, Any] | None:
    """The ISD's ``naif_keywords`` object (kept as read), None when absent."""
    keywords = raw.get("naif_keywords")
    if keywords is not None and not isinstance(keywords, dict):
        raise CameraError(f"naif_keywords must be an object, found {type(keywords).__name__}")
    return keywords


def _check_geometry(isd: Isd) -> None:
    rotation = isd.constant_rotation
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6):
        raise CameraError("instrument_pointing.constant_rotation is not a rotation matrix")
    if isd.focal_length_mm <= 0:
        raise CameraError(f"focal length must be positive, found {isd.focal_length_mm}")
    if np.any(isd.line_scan_rate[:, 2] <= 0):
        raise CameraError("line_scan_rate: seconds per line must be positive")
    if len(isd.positions.times) < 2 or len(isd.pointing.times) < 2:
        raise CameraError("position and pointing tables need at least two records")
