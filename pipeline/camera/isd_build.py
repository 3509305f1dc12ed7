"""Build an OHRC camera (a CSM linescan ISD in ALE's format) without ISIS (docs/cameras.md).

The tables follow ALE's OHRC ISDs: ephemeris times from the label's UTC start and stop
through the leap-second kernel; positions and pointing at 101 times evenly spaced from start
to stop; body rotation and Sun at start and stop. Positions are Moon-centred J2000 km and
km/s with light time and stellar aberration (LT+S); pointing quaternions [w, x, y, z] rotate
J2000 into CH2_ORBITER (-152001); the constant rotation takes CH2_ORBITER into the sensor
frame CH2_OHRC_ISIS (-152280) of the USGS addendum; the body rotation takes J2000 into
IAU_MOON, with SPICE's angular velocities. The camera constants come from the instrument
kernels and the NAIF keywords are copied from the kernel pool, as ALE does.

Sources of the states: SPICE kernels (``isd_from_kernels``) or any other ephemeris and
attitude tables on the same times (``assemble_isd``, used by the ``.oat`` reader).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import spiceypy
from spiceypy.utils.exceptions import SpiceyError

from pipeline.camera.isd import KM, Isd, RotationTable, StateTable, parse_isd
from pipeline.camera.isd_writer import isd_to_json
from pipeline.camera.spice_kernels import (
    ORBITER_FRAME,
    SPACECRAFT,
    KernelSet,
    loaded,
    spice_message,
)
from pipeline.errors import CameraError
from pipeline.formats import pvl
from pipeline.formats.label import ProductLabel

TABLE_RECORDS = 101
"""Position and pointing records over the image, as ALE writes for OHRC."""
SENSOR_FRAME = "CH2_OHRC_ISIS"
BODY_FRAME = "IAU_MOON"
OHRC_IK = -152270
MOON = 301
SENSOR_NAME = "CH2_OHRC"
LINE_TIMES = ("label", "span")
_KEYWORD_PATTERNS = (
    f"FRAME_{OHRC_IK}_*",
    f"INS{OHRC_IK}_*",
    f"TKFRAME_{OHRC_IK}_*",
    f"BODY{MOON}_*",
)


@dataclass(frozen=True)
class ImageTiming:
    """When an image was taken: ephemeris seconds (TDB) of its first and last line, its
    size, and the seconds per line chosen (``line_time_source`` "label" or "span")."""

    start_et: float
    stop_et: float
    lines: int
    samples: int
    line_time_s: float
    line_time_source: str
    label_line_time_s: float | None
    span_line_time_s: float  # (stop - start) / lines of the whole image

    @property
    def center_et(self) -> float:
        return (self.start_et + self.stop_et) / 2.0

    def report(self) -> dict[str, Any]:
        """Both line times (seconds) and the one used, for the camera's report."""
        return {
            "line_time_s": self.line_time_s,
            "line_time_source": self.line_time_source,
            "label_line_time_s": self.label_line_time_s,
            "span_line_time_s": self.span_line_time_s,
        }


@dataclass(frozen=True)
class Camera:
    """A built camera: the ISD JSON object and how it was made (``source`` "spice" or
    "oat", the kernels or file used, the timing and any fit figures)."""

    isd: dict[str, Any]
    source: str
    report: dict[str, Any]


def utc_et(utc: datetime) -> float:
    """Ephemeris seconds of a UTC datetime through the loaded leap-second kernel."""
    return float(spiceypy.str2et(utc.strftime("%Y-%m-%dT%H:%M:%S.%f")))


def timing_from_label(label: ProductLabel, line_time: str = "label") -> ImageTiming:
    """The image's timing from its label (needs the pool's leap-second kernel).

    ``line_time`` "label" uses the label's line time, as ALE does, "span" the time from
    start to stop over the whole image's lines (an ISIS crop's AlphaCube gives them). The
    label's value is used when the other is asked for and missing, and vice versa.
    """
    if line_time not in LINE_TIMES:
        raise CameraError(f"line time {line_time!r}: choose one of {', '.join(LINE_TIMES)}")
    start, stop = utc_et(label.start_utc), utc_et(label.stop_utc)
    span = (stop - start) / _full_lines(label)
    chosen = label.line_time_s if line_time == "label" and label.line_time_s else span
    source = "label" if chosen == label.line_time_s else "span"
    return ImageTiming(
        start, stop, label.lines, label.samples, float(chosen), source, label.line_time_s, span
    )


def _full_lines(label: ProductLabel) -> int:
    """Lines of the whole image: the label's, or an ISIS crop's AlphaCube AlphaLines."""
    if label.label_format == "isis":
        alpha = pvl.parse(label.label_path.read_text(errors="replace"), str(label.label_path)).get(
            "IsisCube/AlphaCube/AlphaLines"
        )
        if alpha is not None and isinstance(alpha.value, str) and alpha.value.strip().isdigit():
            return int(alpha.value)
    return label.lines


def table_times(timing: ImageTiming, count: int = TABLE_RECORDS) -> np.ndarray:
    """``count`` ephemeris times evenly spaced from the image's start to its stop."""
    return np.linspace(timing.start_et, timing.stop_et, count)


def body_rotation(times: np.ndarray) -> RotationTable:
    """J2000 -> IAU_MOON from the loaded planetary constants, with angular velocities."""
    quaternions, rates = [], []
    for t in times:
        rotation, rate = spiceypy.xf2rav(spiceypy.sxform("J2000", BODY_FRAME, t))
        quaternions.append(spiceypy.m2q(rotation))
        rates.append(rate)
    return RotationTable(np.asarray(times, float), np.array(quaternions), np.array(rates))


def constant_rotation(et: float) -> np.ndarray:
    """CH2_ORBITER -> CH2_OHRC_ISIS (3 x 3), from the loaded frames kernels."""
    return np.array(spiceypy.pxform(ORBITER_FRAME, SENSOR_FRAME, et))


def assemble_isd(
    timing: ImageTiming, positions: StateTable, pointing: RotationTable, sun: StateTable
) -> dict[str, Any]:
    """The ALE-format ISD of an OHRC image from its states (J2000, metres, seconds) and the
    instrument and body constants of the loaded kernel pool; checked by ``parse_isd``."""
    pool = {
        name: _pool_value(name)
        for name in (
            "INS-152270_FOCAL_LENGTH",
            "INS-152270_CENTER",
            "INS-152270_TRANSX",
            "INS-152270_TRANSY",
            "INS-152270_OD_K",
        )
    }
    radius_km = float(spiceypy.bodvrd("MOON", "RADII", 3)[1][0])
    to_focal = np.array([[1.0, 0.0, 0.0], pool["INS-152270_TRANSX"], pool["INS-152270_TRANSY"]])
    to_pixels = np.linalg.inv(to_focal)  # rows 1, sample, line; columns 1, x mm, y mm
    isd = Isd(
        path=None,
        model_name="USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL",
        sensor_name=SENSOR_NAME,
        image_lines=timing.lines,
        image_samples=timing.samples,
        line_scan_rate=np.array([[0.5, timing.start_et - timing.center_et, timing.line_time_s]]),
        starting_ephemeris_time=timing.start_et,
        center_ephemeris_time=timing.center_et,
        radius_m=radius_km * KM,
        focal_length_mm=float(pool["INS-152270_FOCAL_LENGTH"][0]),
        detector_center_line=float(pool["INS-152270_CENTER"][1]),
        detector_center_sample=float(pool["INS-152270_CENTER"][0]),
        focal2pixel_lines=to_pixels[2],
        focal2pixel_samples=to_pixels[1],
        starting_detector_line=0.0,
        starting_detector_sample=0.0,
        detector_line_summing=1.0,
        detector_sample_summing=1.0,
        radial_distortion=np.asarray(pool["INS-152270_OD_K"], float),
        positions=positions,
        pointing=pointing,
        constant_rotation=constant_rotation(timing.start_et),
        body_rotation=body_rotation(np.array([timing.start_et, timing.stop_et])),
        sun=sun,
        naif_keywords=naif_keywords(),
    )
    data = isd_to_json(isd)
    parse_isd(data)
    return data


def _pool_value(name: str) -> list[Any]:
    """A numeric kernel-pool variable; CameraError naming the kernel it should come from."""
    try:
        return list(spiceypy.gdpool(name, 0, 100))
    except SpiceyError:
        raise CameraError(
            f"kernel pool variable {name} not found: load the OHRC instrument "
            "kernel (ch2_ohr_v01.ti) and its addendum (ohrcAddendum001.ti)"
        ) from None


def naif_keywords() -> dict[str, Any]:
    """The kernel-pool keywords ALE copies into OHRC ISDs: body and frame codes, then the
    OHRC instrument, frame and body variables (numbers as floats, one value unwrapped)."""
    keywords: dict[str, Any] = {"BODY_FRAME_CODE": 10020, "BODY_CODE": MOON}
    for pattern in _KEYWORD_PATTERNS:
        try:
            names = spiceypy.gnpool(pattern, 0, 1000)
        except SpiceyError:  # no variable matches
            continue
        for name in sorted(names):
            keywords[name] = _keyword(name)
    return keywords


def _keyword(name: str) -> Any:
    count, kind = spiceypy.dtpool(name)
    values = (
        list(spiceypy.gcpool(name, 0, count))
        if kind == "C"
        else [float(v) for v in spiceypy.gdpool(name, 0, count)]
    )
    return values[0] if count == 1 else values


def spice_states(target: str, times: np.ndarray) -> StateTable:
    """States of ``target`` relative to the Moon, J2000, LT+S, in metres and m/s."""
    states = np.array([spiceypy.spkezr(target, t, "J2000", "LT+S", "MOON")[0] for t in times])
    return StateTable(np.asarray(times, float), states[:, :3] * KM, states[:, 3:] * KM)


def spice_pointing(times: np.ndarray) -> RotationTable:
    """J2000 -> CH2_ORBITER quaternions [w, x, y, z] from the loaded CK."""
    return RotationTable(
        np.asarray(times, float),
        np.array([spiceypy.m2q(spiceypy.pxform("J2000", ORBITER_FRAME, t)) for t in times]),
    )


def isd_from_kernels(label: ProductLabel, kernels: KernelSet, line_time: str = "label") -> Camera:
    """The camera of one product from SPICE kernels, loading only the kernels its time
    needs; CameraError naming what no kernel covers."""
    with loaded(()):
        timing = timing_from_label(label, line_time)
    files = kernels.select(timing.start_et, timing.stop_et)
    with loaded(files):
        try:
            times = table_times(timing)
            ends = np.array([timing.start_et, timing.stop_et])
            isd = assemble_isd(
                timing,
                spice_states(SPACECRAFT, times),
                spice_pointing(times),
                spice_states("SUN", ends),
            )
        except SpiceyError as exc:
            raise CameraError(
                f"{label.product_id}: SPICE could not evaluate the camera ({spice_message(exc)})"
            ) from None
    binary = [str(f) for f in files if f.suffix.lower() in (".bsp", ".bc")]
    return Camera(isd, "spice", {**timing.report(), "kernels": binary})


def camera_path(label: ProductLabel, out: Path | None = None) -> Path:
    """Where ``ohrc camera`` writes a product's ISD: ``<product id>_isd.json`` beside the
    label, or in ``out``."""
    return (out or label.label_path.parent) / f"{label.product_id}_isd.json"
