"""ISRO's orbit and attitude files (``.oat`` and its header ``.oath``), the ones each OHRC
product carries in its ``miscellaneous/`` folder: reading, checking and writing them.

Format, as ISRO's ``miscellaneous`` readme of the Chandrayaan-2 bundles describes it: ASCII,
one record a line, a record every 512 ms while the payload runs, each field in fixed columns
(Fortran A, I and F edit descriptors). A value that fills its width touches its neighbour
(the block length runs into the year, a five-digit orbit number into the slant range), so
fields are cut at their columns and never split at spaces. A record (628 bytes) holds, in
this order:

- "ORBTATTD" (A8), record number in the file (I6), block length in bytes (I4);
- UTC year, month, day, hour, minute, second, millisecond (7I4);
- the Moon's position from the Earth (3F20.6, km, J2000);
- the spacecraft's position (3F20.6, km) and velocity (3F12.6, km/s), J2000 axes, centred
  on the body the header's mission phase names (the Moon in the lunar phase);
- the attitude quaternion, inertial to body, Q1..Q4 (4F14.10), then the quaternions of the
  Earth-fixed and of the lunar-fixed IAU frames (4F14.10 each);
- latitude and longitude of the sub-satellite point, solar azimuth and elevation, latitude
  and longitude of the boresight's ground point (6F14.8, degrees);
- altitude (F12.3, km), angle of the +roll axis from the velocity (F12.3, deg), eclipse flag
  (I1: 0 none, 1 umbra, 2 penumbra), emission, phase and yaw-axis-to-nadir angles (3F9.3,
  deg), slant range (F10.3, km), orbit number (I5), solar zenith angle and payload axis to
  velocity angle (2F9.3, deg), yaw, roll and pitch (3F16.8, deg), 41 spare bytes.

The header (201 bytes): "ORBTATTD-HDR" (A12), project name (A21), header block length
(I6), station (A4), UTC of the first and of the last record (7I4 each), record count (I6),
record length (I6), attitude source (I1: 1 or 2 star sensor, 3 inertial quaternions),
mission phase (I1: 1 Earth-centred, 3 Moon-centred), 88 spare bytes.

Times: UTC as written, ephemeris seconds (TDB) through ``pipeline.timeutil`` (str2et's
formula). Everything kept is SI: metres, m/s, seconds; angles stay in degrees.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.camera.isd import KM
from pipeline.constants import MOON_RADIUS_M
from pipeline.errors import CameraError
from pipeline.fileio import atomic_output
from pipeline.timeutil import et_to_utc, utc_to_et

RECORD_TYPE = "ORBTATTD"
HEADER_TYPE = "ORBTATTD-HDR"
PROJECT = "CHANDRAYAAN-2 MISSION"
MOON_CENTRED = 3
MAX_GAP_INTERVALS = 3.0
"""Consecutive records farther apart than this many record intervals over the image are a
gap the camera refuses."""
MAX_RADIUS_M = MOON_RADIUS_M + 20_000e3
"""Moon-centred positions lie between the Moon's surface and this distance (metres)."""
QUATERNION_NORM_TOLERANCE = 1e-4


@dataclass(frozen=True)
class _Field:
    """``count`` consecutive values of one Fortran edit descriptor (A text, I integer, F
    fixed point), ``width`` characters each; ``scale`` turns file units into SI."""

    name: str
    label: str
    count: int
    kind: str
    width: int
    decimals: int = 0
    scale: float = 1.0


_RECORD_FIELDS = (
    _Field("record_type", "record type", 1, "A", 8),
    _Field("record_number", "record number", 1, "I", 6),
    _Field("block_length", "block length", 1, "I", 4),
    _Field("utc", "UTC", 7, "I", 4),
    _Field("moon_position_m", "Moon position from the Earth", 3, "F", 20, 6, KM),
    _Field("positions_m", "spacecraft position", 3, "F", 20, 6, KM),
    _Field("velocities_m_s", "spacecraft velocity", 3, "F", 12, 6, KM),
    _Field("attitude", "attitude quaternion", 4, "F", 14, 10),
    _Field("earth_fixed", "Earth-fixed quaternion", 4, "F", 14, 10),
    _Field("lunar_fixed", "lunar-fixed quaternion", 4, "F", 14, 10),
    _Field("subsatellite_lat_deg", "sub-satellite latitude", 1, "F", 14, 8),
    _Field("subsatellite_lon_deg", "sub-satellite longitude", 1, "F", 14, 8),
    _Field("sun_azimuth_deg", "solar azimuth", 1, "F", 14, 8),
    _Field("sun_elevation_deg", "solar elevation", 1, "F", 14, 8),
    _Field("boresight_lat_deg", "boresight latitude", 1, "F", 14, 8),
    _Field("boresight_lon_deg", "boresight longitude", 1, "F", 14, 8),
    _Field("altitude_m", "altitude", 1, "F", 12, 3, KM),
    _Field("roll_velocity_angle_deg", "roll axis to velocity angle", 1, "F", 12, 3),
    _Field("eclipse", "eclipse status", 1, "I", 1),
    _Field("emission_deg", "emission angle", 1, "F", 9, 3),
    _Field("phase_deg", "phase angle", 1, "F", 9, 3),
    _Field("yaw_nadir_deg", "yaw axis to nadir angle", 1, "F", 9, 3),
    _Field("slant_range_m", "slant range", 1, "F", 10, 3, KM),
    _Field("orbit", "orbit number", 1, "I", 5),
    _Field("solar_zenith_deg", "solar zenith angle", 1, "F", 9, 3),
    _Field("fov_velocity_angle_deg", "payload axis to velocity angle", 1, "F", 9, 3),
    _Field("yaw_deg", "yaw", 1, "F", 16, 8),
    _Field("roll_deg", "roll", 1, "F", 16, 8),
    _Field("pitch_deg", "pitch", 1, "F", 16, 8),
    _Field("spare", "spare", 1, "A", 41),
)
_HEADER_FIELDS = (
    _Field("record_type", "record type", 1, "A", 12),
    _Field("project", "project name", 1, "A", 21),
    _Field("block_length", "block length", 1, "I", 6),
    _Field("station", "station", 1, "A", 4),
    _Field("start_utc", "first record's UTC", 7, "I", 4),
    _Field("end_utc", "last record's UTC", 7, "I", 4),
    _Field("records", "record count", 1, "I", 6),
    _Field("record_length", "record length", 1, "I", 6),
    _Field("attitude_source", "attitude source", 1, "I", 1),
    _Field("mission_phase", "mission phase", 1, "I", 1),
    _Field("spare", "spare", 1, "A", 88),
)
RECORD_LENGTH = sum(f.count * f.width for f in _RECORD_FIELDS)  # 628
HEADER_LENGTH = sum(f.count * f.width for f in _HEADER_FIELDS)  # 201
_RECORD_NEEDED = RECORD_LENGTH - _RECORD_FIELDS[-1].width  # up to the pitch angle
_HEADER_NEEDED = HEADER_LENGTH - _HEADER_FIELDS[-1].width
_NUMBER = {"I": re.compile(r"\s*[-+]?\d+\s*"), "F": re.compile(r"\s*[-+]?(\d+\.?\d*|\.\d+)\s*")}
_VALUE_COLUMNS = tuple(f.name for f in _RECORD_FIELDS if f.kind != "A" and f.name != "utc")


# --- records ----------------------------------------------------------------------------


@dataclass(frozen=True)
class OatHeader:
    """The ``.oath`` header of an orbit and attitude file."""

    project: str
    block_length: int
    station: str
    start_utc: datetime
    end_utc: datetime
    records: int
    record_length: int
    attitude_source: int  # 1, 2: star sensor 1, 2; 3: inertial quaternions
    mission_phase: int  # 1 Earth-centred, 3 Moon-centred


@dataclass(frozen=True, eq=False)
class OatRecords:
    """The records of one ``.oat`` file as arrays (one row a record), in SI units.

    Positions (m) and velocities (m/s) are J2000, Moon-centred; ``moon_position_m`` is the
    Moon from the Earth (J2000). Quaternions are kept as stored (4 numbers, reading
    undecided: see ``Convention``). Angles are degrees, lengths metres.
    """

    path: Path | None
    header: OatHeader | None
    file_lines: np.ndarray  # (n,) line of each record in its file, from 1
    utc: tuple[datetime, ...]
    et: np.ndarray  # (n,) ephemeris seconds (TDB)
    record_number: np.ndarray
    block_length: np.ndarray
    moon_position_m: np.ndarray  # (n, 3)
    positions_m: np.ndarray  # (n, 3)
    velocities_m_s: np.ndarray  # (n, 3)
    attitude: np.ndarray  # (n, 4) inertial to body, as stored
    earth_fixed: np.ndarray  # (n, 4) as stored
    lunar_fixed: np.ndarray  # (n, 4) as stored
    subsatellite_lat_deg: np.ndarray
    subsatellite_lon_deg: np.ndarray
    sun_azimuth_deg: np.ndarray
    sun_elevation_deg: np.ndarray
    boresight_lat_deg: np.ndarray
    boresight_lon_deg: np.ndarray
    altitude_m: np.ndarray
    roll_velocity_angle_deg: np.ndarray
    eclipse: np.ndarray
    emission_deg: np.ndarray
    phase_deg: np.ndarray
    yaw_nadir_deg: np.ndarray
    slant_range_m: np.ndarray
    orbit: np.ndarray
    solar_zenith_deg: np.ndarray
    fov_velocity_angle_deg: np.ndarray
    yaw_deg: np.ndarray
    roll_deg: np.ndarray
    pitch_deg: np.ndarray

    def __len__(self) -> int:
        return len(self.et)

    def where(self, i: int) -> str:
        """``<file>, line <n>`` of record ``i``, for messages."""
        return f"{self.path or 'OAT records'}, line {int(self.file_lines[i])}"


def oat_records(
    utc: Sequence[datetime],
    *,
    path: Path | None = None,
    header: OatHeader | None = None,
    file_lines: Sequence[int] | None = None,
    **columns: Any,
) -> OatRecords:
    """Records from columns named as ``OatRecords``' fields (SI units); columns not given are
    zero, except record numbers (1, 2, ...) and block lengths (the record length)."""
    n = len(utc)
    unknown = set(columns) - set(_VALUE_COLUMNS)
    if unknown:
        raise CameraError(f"unknown OAT columns: {', '.join(sorted(unknown))}")
    defaults = {"record_number": np.arange(1, n + 1), "block_length": np.full(n, RECORD_LENGTH)}
    arrays = {}
    for field in _RECORD_FIELDS:
        if field.name in _VALUE_COLUMNS:
            shape = (n,) if field.count == 1 else (n, field.count)
            kind = int if field.kind == "I" else float
            value = columns.get(field.name, defaults.get(field.name, np.zeros(shape)))
            arrays[field.name] = np.asarray(value, dtype=kind).reshape(shape)
    lines = np.arange(1, n + 1) if file_lines is None else np.asarray(file_lines, int)
    return OatRecords(
        path=path,
        header=header,
        file_lines=lines,
        utc=tuple(utc),
        et=np.array([utc_to_et(u) for u in utc]),
        **arrays,
    )


# --- reading ------------------------------------------------------------------------------


def read_oat(path: str | Path) -> OatRecords:
    """Read an ``.oat`` file (and the ``.oath`` beside it, when there is one).

    CameraError naming the file and line for a short record, a field that is blank, NaN or
    not a number, an invalid time, a time not after the previous record's, a quaternion not
    of unit norm, or positions that are not Moon-centred.
    """
    path = Path(path)
    oath = path.with_suffix(".oath")
    header = read_oath(oath) if oath.is_file() else None
    if header is not None and header.mission_phase != MOON_CENTRED:
        raise CameraError(
            f"{oath}: mission phase {header.mission_phase} (1 is Earth-centred): "
            f"only Moon-centred files (phase {MOON_CENTRED}) make a lunar camera"
        )
    rows, lines = [], []
    for number, line in enumerate(_read_text(path).splitlines(), start=1):
        if not line.strip():
            continue
        where = f"{path}, line {number}"
        if not line.startswith(RECORD_TYPE):
            raise CameraError(f"{where}: not an {RECORD_TYPE} record (starts {line[:16]!r})")
        if len(line) < _RECORD_NEEDED:
            raise CameraError(
                f"{where}: short record, {len(line)} characters where an OAT "
                f"record has {RECORD_LENGTH} ({_RECORD_NEEDED} up to the pitch)"
            )
        rows.append(_read_fields(line, _RECORD_FIELDS, where))
        lines.append(number)
    if not rows:
        raise CameraError(f"{path}: no {RECORD_TYPE} record")
    utc = [_utc(row["utc"], f"{path}, line {n}") for row, n in zip(rows, lines)]
    columns = {name: [row[name] for row in rows] for name in _VALUE_COLUMNS}
    records = oat_records(utc, path=path, header=header, file_lines=lines, **columns)
    _check_records(records)
    return records


def read_oath(path: str | Path) -> OatHeader:
    """Read an ``.oath`` header; CameraError naming the file for a malformed one."""
    path = Path(path)
    line = (_read_text(path).splitlines() or [""])[0]
    where = f"{path}, line 1"
    if not line.startswith(HEADER_TYPE):
        raise CameraError(f"{where}: not an {HEADER_TYPE} header (starts {line[:16]!r})")
    if len(line) < _HEADER_NEEDED:
        raise CameraError(
            f"{where}: short header, {len(line)} characters where it has "
            f"{HEADER_LENGTH} ({_HEADER_NEEDED} before the spare bytes)"
        )
    row = _read_fields(line, _HEADER_FIELDS, where)
    return OatHeader(
        project=row["project"],
        block_length=row["block_length"],
        station=row["station"],
        start_utc=_utc(row["start_utc"], where),
        end_utc=_utc(row["end_utc"], where),
        records=row["records"],
        record_length=row["record_length"],
        attitude_source=row["attitude_source"],
        mission_phase=row["mission_phase"],
    )


def _read_text(path: Path) -> str:
    """A file's text (bytes as Latin-1, so no byte is refused here)."""
    try:
        return path.read_bytes().decode("latin-1")
    except FileNotFoundError:
        raise CameraError(f"{path}: orbit and attitude file not found") from None
    except OSError as exc:
        raise CameraError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _read_fields(line: str, fields: Sequence[_Field], where: str) -> dict[str, Any]:
    """Values of every field of one record, cut at their columns (scaled to SI); a field of
    several values gives a list."""
    values: dict[str, Any] = {}
    start = 0
    for field in fields:
        items = []
        for k in range(field.count):
            text = line[start : start + field.width]
            start += field.width
            name = field.label if field.count == 1 else f"{field.label} [{k + 1}]"
            items.append(_value(text, field, name, where))
        values[field.name] = items[0] if field.count == 1 else items
    return values


def _value(text: str, field: _Field, name: str, where: str) -> Any:
    """One field's value: stripped text, an int, or a float in SI units."""
    if field.kind == "A":
        return text.strip()
    if not text.strip():
        raise CameraError(f"{where}: {name} is blank")
    if not _NUMBER[field.kind].fullmatch(text):
        what = "NaN" if "nan" in text.lower() else "not a number"
        raise CameraError(f"{where}: {name} is {text.strip()!r}, {what}")
    return int(text) if field.kind == "I" else float(text) * field.scale


def _utc(parts: Sequence[int], where: str) -> datetime:
    """UTC datetime of year, month, day, hour, minute, second, millisecond; one the
    leap-second table covers (1972 on)."""
    year, month, day, hour, minute, second, millisecond = parts
    try:
        if not 0 <= millisecond < 1000:
            raise ValueError("millisecond must be in 0..999")
        utc = datetime(year, month, day, hour, minute, second, millisecond * 1000, tzinfo=UTC)
        utc_to_et(utc)
        return utc
    except (ValueError, OverflowError) as exc:
        raise CameraError(
            f"{where}: UTC {' '.join(map(str, parts))} is not a valid time ({exc})"
        ) from None


def _check_records(records: OatRecords) -> None:
    """Times strictly increasing, quaternions of unit norm, positions Moon-centred."""
    steps = np.diff(records.et)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0)) + 1
        raise CameraError(
            f"{records.where(i)}: time {records.utc[i].isoformat()} is not after "
            f"the previous record's ({records.utc[i - 1].isoformat()}, line "
            f"{int(records.file_lines[i - 1])})"
        )
    for name in ("attitude", "lunar_fixed"):
        norms = np.linalg.norm(getattr(records, name), axis=1)
        bad = np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE
        if np.any(bad):
            i = int(np.argmax(bad))
            raise CameraError(
                f"{records.where(i)}: {name.replace('_', '-')} quaternion has "
                f"norm {norms[i]:.6f}, not 1"
            )
    radii = np.linalg.norm(records.positions_m, axis=1)
    bad = (radii < MOON_RADIUS_M) | (radii > MAX_RADIUS_M)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise CameraError(
            f"{records.where(i)}: spacecraft {radii[i] / KM:.1f} km from the "
            "centre: positions are not Moon-centred"
        )


def check_coverage(
    records: OatRecords,
    start_et: float,
    stop_et: float,
    max_gap_intervals: float = MAX_GAP_INTERVALS,
) -> float:
    """The record interval (s, the median step) after checking that the records cover the
    image from ``start_et`` to ``stop_et`` (ephemeris seconds): one record at or before the
    start, one at or after the stop, and no two consecutive records over the image farther
    apart than ``max_gap_intervals`` intervals. CameraError naming the gap otherwise."""
    if len(records) < 2:
        raise CameraError(f"{records.path}: {len(records)} record; a camera needs at least two")
    et = records.et
    interval = float(np.median(np.diff(et)))
    image = f"the image ({_utc_text(start_et)} to {_utc_text(stop_et)})"
    if et[0] > start_et:
        raise CameraError(
            f"{records.where(0)}: the first record ({records.utc[0].isoformat()}) "
            f"is {et[0] - start_et:.3f} s after the start of {image}"
        )
    if et[-1] < stop_et:
        raise CameraError(
            f"{records.where(-1)}: the last record ({records.utc[-1].isoformat()}) "
            f"is {stop_et - et[-1]:.3f} s before the end of {image}"
        )
    steps = np.diff(et)
    gaps = (steps > max_gap_intervals * interval) & (et[1:] > start_et) & (et[:-1] < stop_et)
    if np.any(gaps):
        i = int(np.argmax(gaps))
        raise CameraError(
            f"{records.path}: a gap of {steps[i]:.3f} s over {image}: no record "
            f"between line {int(records.file_lines[i])} "
            f"({records.utc[i].isoformat()}) and line "
            f"{int(records.file_lines[i + 1])} ({records.utc[i + 1].isoformat()}); "
            f"records come every {interval:.3f} s"
        )
    return interval


def _utc_text(et: float) -> str:
    """UTC of an ephemeris time to the millisecond, for messages."""
    return f"{et_to_utc(et):%Y-%m-%dT%H:%M:%S.%f}"[:-3]


# --- writing ------------------------------------------------------------------------------


def write_oat(path: str | Path, records: OatRecords) -> None:
    """Write ``records`` as an ``.oat`` file in ISRO's columns and its ``.oath`` header beside
    it (the records' own header, else one describing them: Moon-centred, attitude from
    inertial quaternions). Values fill their full widths where they need them, so fields
    touch as in real files. CameraError for a value too wide for its field or a time that is
    not a whole millisecond."""
    path = Path(path)
    lines = [_write_fields(_record_values(records, i), _RECORD_FIELDS) for i in range(len(records))]
    header = records.header or _header_of(records)
    head = _write_fields(
        {
            **asdict(header),
            "record_type": HEADER_TYPE,
            "spare": "",
            "start_utc": _utc_parts(header.start_utc),
            "end_utc": _utc_parts(header.end_utc),
        },
        _HEADER_FIELDS,
    )
    for target, text in ((path, "\n".join(lines) + "\n"), (path.with_suffix(".oath"), head + "\n")):
        with atomic_output(target) as stream:
            stream.write(text.encode("latin-1"))


def _header_of(records: OatRecords) -> OatHeader:
    """A header describing ``records``: Moon-centred, attitude from inertial quaternions."""
    return OatHeader(
        project=PROJECT,
        block_length=HEADER_LENGTH,
        station="BLR$",
        start_utc=records.utc[0],
        end_utc=records.utc[-1],
        records=len(records),
        record_length=RECORD_LENGTH,
        attitude_source=3,
        mission_phase=MOON_CENTRED,
    )


def _record_values(records: OatRecords, i: int) -> dict[str, Any]:
    """Record ``i``'s values by field name (SI units, times as their seven parts)."""
    values: dict[str, Any] = {
        "record_type": RECORD_TYPE,
        "spare": "",
        "utc": _utc_parts(records.utc[i]),
    }
    for name in _VALUE_COLUMNS:
        row = getattr(records, name)[i]
        values[name] = row.tolist()
    return values


def _utc_parts(utc: datetime) -> list[int]:
    """Year, month, day, hour, minute, second and millisecond of a whole-millisecond UTC."""
    utc = utc.astimezone(UTC)
    if utc.microsecond % 1000:
        raise CameraError(f"OAT times are whole milliseconds, {utc.isoformat()} is not")
    return [utc.year, utc.month, utc.day, utc.hour, utc.minute, utc.second, utc.microsecond // 1000]


def _write_fields(values: dict[str, Any], fields: Sequence[_Field]) -> str:
    """One record's text: each value in its field's columns (SI values back to file units)."""
    out = []
    for field in fields:
        items = values[field.name]
        for item in items if field.count > 1 else [items]:
            out.append(_format(item, field))
    return "".join(out)


def _format(value: Any, field: _Field) -> str:
    """One value in its field's columns: text left-aligned, numbers right-aligned (SI values
    back in file units); CameraError when it needs more columns."""
    if field.kind == "A":
        text = f"{value:<{field.width}}"
    elif field.kind == "I":
        text = f"{int(value):>{field.width}d}"
    else:
        text = f"{value / field.scale:>{field.width}.{field.decimals}f}"
    if len(text) != field.width:
        raise CameraError(f"{field.label} {value!r} does not fit its {field.width} columns")
    return text


# --- quaternion readings --------------------------------------------------------------------
