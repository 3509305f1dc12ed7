"""Write an ``Isd`` as a CSM linescan ISD JSON file in ALE's layout (the inverse of ``load_isd``).

Keys, nesting and units follow the ISDs ALE writes for OHRC: positions and velocities in km
and km/s, radii in km, quaternions [w, x, y, z], ``constant_rotation`` as 9 numbers row by
row. What ``Isd`` does not hold gets the fixed OHRC values below (platform name, NAIF frame
and body codes, reference heights); ``naif_keywords`` are the ISD's own when it has them
(read from a file or the kernel pool), else derived from the camera. ``body_rotation``
carries its own angular velocities when it has them, else rates derived from its
quaternions; ``instrument_pointing`` has none (null), as in ALE's OHRC ISDs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.camera.isd import KM, Isd, RotationTable, StateTable, parse_isd
from pipeline.fileio import atomic_output

ISIS_CAMERA_VERSION = 1
PLATFORM_NAME = "Chandrayaan-2"
INTERPOLATION_METHOD = "lagrange"
REFERENCE_HEIGHT = {"maxheight": 1000, "minheight": -1000, "unit": "m"}
J2000 = 1
MOON_BODY_CODE = 301
MOON_BODY_FRAME = 10020
SPACECRAFT_CODE = -152
SPACECRAFT_FRAME = -152001
OHRC_FRAME = -152270
OHRC_ISIS_FRAME = -152280  # the sensor frame ALE's OHRC model uses
OHRC_FRAME_NAME = "CH2_OHRC"
OHRC_DETECTOR_SAMPLES = 12000
OHRC_DETECTOR_LINES = 1
BODY_FRAMES = [MOON_BODY_FRAME, J2000]
POINTING_FRAMES = [SPACECRAFT_FRAME, J2000]
CONSTANT_FRAMES = [OHRC_ISIS_FRAME, OHRC_FRAME, SPACECRAFT_FRAME]
_INS = f"INS{OHRC_FRAME}_"
_FRAME = f"FRAME_{OHRC_FRAME}_"


def write_isd(isd: Isd, path: Path) -> None:
    """Write ``isd`` as ISD JSON at ``path`` (atomically), after checking that ``load_isd``
    would accept it (CameraError otherwise)."""
    data = isd_to_json(isd)
    parse_isd(data, Path(path))
    write_isd_json(data, Path(path))


def write_isd_json(data: dict[str, Any], path: Path) -> None:
    """Write an ISD JSON object that ``parse_isd`` accepted (as ``isd_build.assemble_isd``'s
    are) at ``path``, atomically: indented, no NaN, one final newline."""
    with atomic_output(Path(path)) as stream:
        stream.write(json.dumps(data, indent=2, allow_nan=False).encode() + b"\n")


def isd_to_json(isd: Isd) -> dict[str, Any]:
    """The JSON object of ``isd`` in ALE's key order (lengths km, times s, angles rad)."""
    radius_km = isd.radius_m / KM
    return {
        "isis_camera_version": ISIS_CAMERA_VERSION,
        "image_lines": isd.image_lines,
        "image_samples": isd.image_samples,
        "name_platform": PLATFORM_NAME,
        "name_sensor": isd.sensor_name,
        "reference_height": dict(REFERENCE_HEIGHT),
        "name_model": isd.model_name,
        "interpolation_method": INTERPOLATION_METHOD,
        "line_scan_rate": isd.line_scan_rate.tolist(),
        "starting_ephemeris_time": isd.starting_ephemeris_time,
        "center_ephemeris_time": isd.center_ephemeris_time,
        "radii": {"semimajor": radius_km, "semiminor": radius_km, "unit": "km"},
        "body_rotation": _rotation_json(
            isd.body_rotation, BODY_FRAMES, _body_rates(isd.body_rotation)
        ),
        "instrument_pointing": {
            **_rotation_json(isd.pointing, POINTING_FRAMES, None),
            "constant_frames": list(CONSTANT_FRAMES),
            "constant_rotation": isd.constant_rotation.ravel().tolist(),
        },
        "naif_keywords": isd.naif_keywords or _naif_keywords(isd),
        "detector_sample_summing": _whole(isd.detector_sample_summing),
        "detector_line_summing": _whole(isd.detector_line_summing),
        "focal_length_model": {"focal_length": isd.focal_length_mm},
        "detector_center": {"line": isd.detector_center_line, "sample": isd.detector_center_sample},
        "focal2pixel_lines": isd.focal2pixel_lines.tolist(),
        "focal2pixel_samples": isd.focal2pixel_samples.tolist(),
        "optical_distortion": {"radial": {"coefficients": isd.radial_distortion.tolist()}},
        "starting_detector_line": _whole(isd.starting_detector_line),
        "starting_detector_sample": _whole(isd.starting_detector_sample),
        "instrument_position": _state_json(isd.positions),
        "sun_position": _state_json(isd.sun),
    }


def _rotation_json(
    table: RotationTable, frames: list[int], angular_velocities: np.ndarray | None
) -> dict[str, Any]:
    """A rotation table (``ck_`` keys): quaternions [w, x, y, z] from J2000 into the first of
    ``frames``, angular velocities rad/s or null."""
    return {
        "time_dependent_frames": list(frames),
        **_table_span("ck", table.times),
        "ephemeris_times": table.times.tolist(),
        "quaternions": table.quaternions.tolist(),
        "angular_velocities": None if angular_velocities is None else angular_velocities.tolist(),
        "reference_frame": J2000,
    }


def _state_json(table: StateTable) -> dict[str, Any]:
    """A state table (``spk_`` keys): positions km and velocities km/s (or null), J2000."""
    return {
        **_table_span("spk", table.times),
        "ephemeris_times": table.times.tolist(),
        "positions": (table.positions / KM).tolist(),
        "velocities": None if table.velocities is None else (table.velocities / KM).tolist(),
        "reference_frame": J2000,
    }


def _table_span(kind: str, times: np.ndarray) -> dict[str, Any]:
    """The ``<kind>_table_start_time``, ``_end_time`` (ephemeris seconds) and
    ``_original_size`` (record count) of a table."""
    return {
        f"{kind}_table_start_time": float(times[0]),
        f"{kind}_table_end_time": float(times[-1]),
        f"{kind}_table_original_size": len(times),
    }


def _body_rates(table: RotationTable) -> np.ndarray | None:
    """The body rotation's angular velocities: the table's own (SPICE's, when built from
    kernels), else derived from its quaternions."""
    if table.angular_velocities is not None:
        return table.angular_velocities
    return _angular_velocities(table)


def _angular_velocities(table: RotationTable) -> np.ndarray | None:
    """Angular velocity (rad/s, J2000 axes) of the table's frame relative to J2000 at each
    record, None for a single record.

    The frame turns at a constant rate between records (as ``slerp`` interpolates it); a
    record gets the mean rate of the intervals either side of it.
    """
    if len(table.times) < 2:
        return None
    rotations = Rotation.from_quat(table.quaternions[:, [1, 2, 3, 0]])
    # A point fixed in the frame has J2000 coordinates R(t)^-1 p: over an interval they turn
    # by R(t1)^-1 R(t0), a rotation about the angular velocity.
    turns = (rotations[1:].inv() * rotations[:-1]).as_rotvec()
    rates = turns / np.diff(table.times)[:, None]
    return np.vstack([rates[:1], (rates[:-1] + rates[1:]) / 2.0, rates[-1:]])


def _naif_keywords(isd: Isd) -> dict[str, Any]:
    """The NAIF kernel keywords ALE copies into OHRC ISDs: body and frame codes, the OHRC
    frame, and the camera (focal length mm, pixel size m, detector centre, pixel <-> focal
    plane mm transforms)."""
    radius_km = isd.radius_m / KM
    pixels_per_mm = float(np.hypot(*isd.focal2pixel_samples[1:]))
    to_focal_x, to_focal_y = _focal_plane_transforms(isd)
    return {
        "BODY_FRAME_CODE": MOON_BODY_FRAME,
        "BODY_CODE": MOON_BODY_CODE,
        f"{_FRAME}CENTER": float(SPACECRAFT_CODE),
        f"{_FRAME}CLASS": 4.0,  # a fixed offset frame
        f"{_FRAME}CLASS_ID": float(OHRC_FRAME),
        f"{_FRAME}NAME": OHRC_FRAME_NAME,
        f"{_INS}CENTER": [isd.detector_center_sample, isd.detector_center_line],
        f"{_INS}FOCAL_LENGTH": isd.focal_length_mm,
        f"{_INS}ITRANSL": isd.focal2pixel_lines.tolist(),
        f"{_INS}ITRANSS": isd.focal2pixel_samples.tolist(),
        f"{_INS}PIXEL_LINES": float(OHRC_DETECTOR_LINES),
        f"{_INS}PIXEL_SAMPLES": float(OHRC_DETECTOR_SAMPLES),
        f"{_INS}PIXEL_SIZE": 1e-3 / pixels_per_mm,
        f"{_INS}TRANSX": to_focal_x,
        f"{_INS}TRANSY": to_focal_y,
        f"BODY{MOON_BODY_CODE}_RADII": [radius_km] * 3,
    }


def _focal_plane_transforms(isd: Isd) -> tuple[list[float], list[float]]:
    """TRANSX and TRANSY: focal-plane x and y (mm) as [constant, per sample, per line], the
    inverse of the pixel transforms ITRANSS and ITRANSL ([constant, per x, per y])."""
    to_pixels = np.array([[1.0, 0.0, 0.0], isd.focal2pixel_samples, isd.focal2pixel_lines])
    to_focal = np.linalg.inv(to_pixels)  # rows: 1, x, y; columns: 1, sample, line
    return to_focal[1].tolist(), to_focal[2].tolist()


def _whole(value: float) -> int | float:
    """A whole number as an int (ALE writes summing and start detector values so)."""
    return int(value) if float(value).is_integer() else value
