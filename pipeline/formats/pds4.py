"""Read an OHRC product label (PDS4 XML or ISIS cube label) into a ``ProductLabel``.

``read_label`` looks at the file's content, not its name: XML is read as a PDS4
``Product_Observational`` label, text beginning ``Object = IsisCube`` as an ISIS cube label.
One table (``FIELDS``) says where each field sits in both formats, how to parse it and which
unit family it belongs to; values are converted to SI by the unit the label states, never by
assumption. Conventions of the result are those of ``pipeline.formats.label``.

Label quirks handled here:

- ``line_exposure_duration`` is labelled ``ms`` everywhere, but 2024 PDS4 labels hold
  162.100 (microseconds in value) where others hold 0.1621 (milliseconds). OHRC line times
  are a fraction of a millisecond, so a value above ``MS_AS_MICROSECONDS_ABOVE`` labelled
  ``ms`` is read as microseconds.
- The ISIS importer writes -1 for numeric values the product lacks; -1 is read as missing.
- ``NA`` (or ``N/A``, or empty text) is read as missing in either format.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path, PurePath, PurePosixPath, PureWindowsPath
from typing import Any

from lxml import etree

from pipeline.errors import LabelError
from pipeline.formats import pvl
from pipeline.formats.label import Corner, ProductLabel

PDS4_NAMESPACES = {
    "pds": "http://pds.nasa.gov/pds4/pds/v1",
    "isda": "https://isda.issdc.gov.in/pds4/isda/v1",
}
MAX_LABEL_BYTES = 4 * 1024 * 1024
"""Labels are kilobytes; a larger XML file is not a label. An attached ISIS cube label is read
from this many leading bytes at most."""
MS_AS_MICROSECONDS_ABOVE = 10.0
INTEGER_LIMIT = 2**63
"""Integers of a label (sizes, offsets, orbits) are below this: 64-bit signed columns."""
"""A line time above this many "ms" is microseconds in value (see the module docstring)."""
OHRC_INSTRUMENT_NAMES = ("ohrc", "orbiter high resolution camera")

UNIT_FACTORS: dict[str, dict[str, float]] = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "microseconds": 1e-6},
    "length": {
        "km": 1e3,
        "m": 1.0,
        "meters": 1.0,
        "mm": 1e-3,
        "micrometer": 1e-6,
        "micrometers": 1e-6,
        "um": 1e-6,
    },
    "scale": {"m/pixel": 1.0, "meters/pixel": 1.0, "m/pix": 1.0},
    "angle": {"deg": 1.0, "degrees": 1.0, "rad": 180.0 / math.pi, "radians": 180.0 / math.pi},
    "bytes": {"byte": 1, "bytes": 1},
}
"""Per unit family, the factor from each accepted unit (lower-case) to the SI unit used in
``ProductLabel`` (seconds, metres, metres per pixel, degrees, bytes)."""

_MISSING_TEXT = {"", "na", "n/a"}
_ISIS_DEFAULT = re.compile(r"-1(\.0*)?")
_INTEGER = re.compile(r"[+-]?[0-9]+")
_NUMBER = re.compile(r"[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?")
_MD5 = re.compile(r"[0-9a-f]{32}")
_PRODUCT_NAME_LEVEL = re.compile(r"ch2_ohr_[a-z](?P<level>[rc])p_", re.I)
_LEVELS = {"raw": "raw", "calibrated": "calibrated"}
_NAME_LEVELS = {"r": "raw", "c": "calibrated"}
_ISIS_PIXEL_TYPES = {
    ("unsignedbyte", "lsb"): "UnsignedByte",
    ("unsignedbyte", "msb"): "UnsignedByte",
    ("unsignedword", "lsb"): "UnsignedLSB2",
    ("unsignedword", "msb"): "UnsignedMSB2",
    ("signedword", "lsb"): "SignedLSB2",
    ("signedword", "msb"): "SignedMSB2",
    ("real", "lsb"): "IEEE754LSBSingle",
    ("real", "msb"): "IEEE754MSBSingle",
}


@dataclass(frozen=True)
class Field:
    """Where one label field sits in each format and how its text is read.

    ``pds4`` is an XPath from the label's root element (prefixes of ``PDS4_NAMESPACES``);
    ``isis`` a ``Block/.../Keyword`` path inside ``Object = IsisCube`` (None: ISIS lacks it).
    ``kind`` names a parser of ``_PARSERS``; ``quantity`` a unit family of ``UNIT_FACTORS``
    (None: unitless). A ``required`` field that is absent raises LabelError; any other is
    None and listed in ``ProductLabel.missing``.
    """

    attr: str  # the ProductLabel attribute it fills; other fields just a name
    pds4: str | None
    isis: str | None
    kind: str
    quantity: str | None = None
    required: bool = False


_TIME = "pds:Observation_Area/pds:Time_Coordinates/pds:"
_PARAMS = "pds:Observation_Area/pds:Mission_Area/isda:Product_Parameters/isda:"
_FILE = "pds:File_Area_Observational/pds:File/pds:"
_ARRAY = "pds:File_Area_Observational/pds:Array_2D_Image/pds:"
_AXIS = _ARRAY + "Axis_Array[normalize-space(pds:axis_name)='{}']/pds:"
_GEOMETRY = "pds:Observation_Area/pds:Mission_Area/isda:Geometry_Parameters/isda:"

FIELDS: tuple[Field, ...] = (
    Field("start_utc", _TIME + "start_date_time", "Instrument/StartTime", "utc", required=True),
    Field("stop_utc", _TIME + "stop_date_time", "Instrument/StopTime", "utc", required=True),
    Field(
        "lines", _AXIS.format("Line") + "elements", "Core/Dimensions/Lines", "count", required=True
    ),
    Field(
        "samples",
        _AXIS.format("Sample") + "elements",
        "Core/Dimensions/Samples",
        "count",
        required=True,
    ),
    Field("data_type", _ARRAY + "Element_Array/pds:data_type", None, "text", required=True),
    Field("offset_bytes", _ARRAY + "offset", None, "int", "bytes", required=True),
    Field("file_name", _FILE + "file_name", None, "file_name"),
    Field("file_size", _FILE + "file_size", None, "int", "bytes"),
    Field("md5", _FILE + "md5_checksum", None, "md5"),
    Field("orbit_number", _PARAMS + "imaging_orbit_number", "Archive/OrbitNumber", "int"),
    Field(
        "line_time_s",
        _PARAMS + "line_exposure_duration",
        "Instrument/LineExposureDuration",
        "float",
        "time",
    ),
    Field(
        "detector_pixel_width_m",
        _PARAMS + "detector_pixel_width",
        "Archive/DetectorPixelWidth",
        "float",
        "length",
    ),
    Field("focal_length_m", _PARAMS + "focal_length", "Archive/FocalLength", "float", "length"),
    Field(
        "altitude_m",
        _PARAMS + "spacecraft_altitude",
        "Archive/SpacecraftAltitude",
        "float",
        "length",
    ),
    Field(
        "pixel_resolution_m",
        _PARAMS + "pixel_resolution",
        "Archive/PixelResolution",
        "float",
        "scale",
    ),
    Field("roll_deg", _PARAMS + "roll", "Archive/Roll", "float", "angle"),
    Field("pitch_deg", _PARAMS + "pitch", "Archive/Pitch", "float", "angle"),
    Field("yaw_deg", _PARAMS + "yaw", "Archive/Yaw", "float", "angle"),
    Field("sun_azimuth_deg", _PARAMS + "sun_azimuth", "Archive/SunAzimuth", "float", "angle"),
    Field("sun_elevation_deg", _PARAMS + "sun_elevation", "Archive/SunElevation", "float", "angle"),
    Field(
        "solar_incidence_deg",
        _PARAMS + "solar_incidence",
        "Archive/SolarIncidence",
        "float",
        "angle",
    ),
    Field(
        "orbit_direction",
        _PARAMS + "orbit_limb_direction",
        "Archive/OrbitLimbDirection",
        "direction",
    ),
    Field("projection", _PARAMS + "projection", "Archive/Projection", "text"),
    Field("area", _PARAMS + "area", "Archive/Area", "text"),
    Field("job_id", _PARAMS + "job_id", "Archive/JobId", "text"),
)

CORNER_SETS = (
    ("refined", _GEOMETRY + "Refined_Corner_Coordinates/isda:"),
    ("system", _GEOMETRY + "System_Level_Coordinates/isda:"),
)
"""Footprint sources in order of preference: the first with all eight values is used."""
CORNER_NAMES = ("upper_left", "upper_right", "lower_right", "lower_left")

_LID = Field(
    "logical_identifier",
    "pds:Identification_Area/pds:logical_identifier",
    None,
    "text",
    required=True,
)
_LEVEL = Field(
    "processing_level",
    "pds:Observation_Area/pds:Primary_Result_Summary/pds:processing_level",
    None,
    "text",
)
_ISIS_START_BYTE = Field("offset_bytes", None, "Core/StartByte", "count", required=True)
_ISIS_PIXEL_TYPE = Field("pixel_type", None, "Core/Pixels/Type", "text", required=True)
_ISIS_BYTE_ORDER = Field("byte_order", None, "Core/Pixels/ByteOrder", "text", required=True)
_ISIS_INSTRUMENT = Field("instrument", None, "Instrument/InstrumentId", "text", required=True)


@dataclass(frozen=True)
class _Raw:
    """A field's text as found in a label, with the unit the label gives it (if any)."""

    text: str
    unit: str | None


def read_label(path: str | Path) -> ProductLabel:
    """Read an OHRC PDS4 label or ISIS cube label; raise LabelError naming file and field."""
    path = Path(path)
    try:
        with path.open("rb") as stream:
            data = stream.read(MAX_LABEL_BYTES + 1)
    except OSError as error:
        raise LabelError(f"{path}: cannot read label: {error.strerror or error}") from error
    head = data.lstrip(b"\xef\xbb\xbf \t\r\n")
    if head.startswith(b"<"):
        if len(data) > MAX_LABEL_BYTES:
            raise LabelError(f"{path}: over {MAX_LABEL_BYTES} bytes of XML, too large for a label")
        return _read_pds4(path, data)
    if re.match(rb"object\s*=\s*isiscube\b", head, re.I):
        return _read_isis(path, data.decode("latin-1"))
    raise LabelError(f"{path}: neither a PDS4 XML label nor an ISIS cube label")


# --- PDS4 -------------------------------------------------------------------------------


def _read_pds4(path: Path, data: bytes) -> ProductLabel:
    """Build the record from PDS4 XML bytes."""
    root = _parse_xml(path, data)
    lid = _pds4_value(path, root, _LID)
    _check_pds4_instrument(path, root, lid)
    _check_axis_order(path, root)
    values = {f.attr: _pds4_value(path, root, f) for f in FIELDS}
    product_id = _pds4_product_id(path, lid, values["file_name"])
    corners, source = _pds4_corners(path, root)
    return _build(
        path,
        "pds4",
        values,
        product_id=product_id,
        processing_level=_processing_level(path, _pds4_value(path, root, _LEVEL), product_id),
        corners=corners,
        corners_source=source,
    )


def _parse_xml(path: Path, data: bytes) -> etree._Element:
    """Parse the XML safely (no entities, no network) and check it is a Product_Observational."""
    parser = etree.XMLParser(
        resolve_entities=False, no_network=True, remove_comments=True, remove_pis=True
    )
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as error:
        raise LabelError(f"{path}: malformed XML: {error}") from error
    expected = f"{{{PDS4_NAMESPACES['pds']}}}Product_Observational"
    if root.tag != expected:
        raise LabelError(
            f"{path}: root element is {root.tag!r}, not a PDS4 Product_Observational ({expected})"
        )
    return root


def _pds4_value(path: Path, root: etree._Element, field: Field) -> Any:
    """Read and convert one field of a PDS4 label."""
    return _convert(path, field, _pds4_raw(path, root, field.pds4 or ""), _display(field.pds4))


def _pds4_raw(path: Path, root: etree._Element, xpath: str) -> _Raw | None:
    """The text and unit of the one element at ``xpath``, or None when absent or empty."""
    found = root.xpath(xpath, namespaces=PDS4_NAMESPACES)
    if len(found) > 1:
        raise LabelError(f"{path}: {_display(xpath)} appears {len(found)} times")
    if not found:
        return None
    return _Raw((found[0].text or "").strip(), found[0].get("unit"))


def _check_pds4_instrument(path: Path, root: etree._Element, lid: str) -> None:
    """Reject labels of other instruments: the Instrument component's name decides, or the
    logical identifier when the label names no instrument."""
    components = root.xpath(
        "pds:Observation_Area/pds:Observing_System/pds:Observing_System_Component",
        namespaces=PDS4_NAMESPACES,
    )
    names = [
        " ".join(c.findtext("pds:name", "", PDS4_NAMESPACES).split()).lower()
        for c in components
        if c.findtext("pds:type", "", PDS4_NAMESPACES).strip().lower() == "instrument"
    ]
    is_ohrc = (
        any(n in name for name in names for n in OHRC_INSTRUMENT_NAMES)
        if names
        else "ohr" in lid.lower()
    )
    if not is_ohrc:
        raise LabelError(
            f"{path}: not an OHRC label (instrument {', '.join(names) or '?'}, "
            f"logical_identifier {lid})"
        )


def _check_axis_order(path: Path, root: etree._Element) -> None:
    """Only line-major arrays (Line axis 1, Sample axis 2, last index fastest) are readable."""
    for axis, expected in (("Line", "1"), ("Sample", "2")):
        number = _pds4_raw(path, root, _AXIS.format(axis) + "sequence_number")
        if number is not None and number.text != expected:
            raise LabelError(
                f"{path}: Axis_Array {axis} has sequence_number {number.text}; "
                f"only Line = 1, Sample = 2 (row-major lines) is supported"
            )


def _pds4_product_id(path: Path, lid: str, file_name: str | None) -> str:
    """The logical identifier's last part, spelt as the image file name spells it."""
    tail = lid.rsplit(":", 1)[-1]
    if not tail:
        raise LabelError(f"{path}: logical_identifier {lid!r} has no product part")
    stem = PurePath(file_name).stem if file_name else None
    return stem if stem and stem.lower() == tail.lower() else tail


def _pds4_corners(
    path: Path, root: etree._Element
) -> tuple[tuple[Corner, Corner, Corner, Corner] | None, str | None]:
    """Footprint corners (UL, UR, LR, LL; lon 0..360 east) and their source, or (None, None)."""
    for source, parent in CORNER_SETS:
        angles = [
            _pds4_value(path, root, Field(name, parent + name, None, "float", "angle"))
            for corner in CORNER_NAMES
            for name in (f"{corner}_latitude", f"{corner}_longitude")
        ]
        if None not in angles:
            upper_left, upper_right, lower_right, lower_left = (
                _corner(path, source, lat, lon) for lat, lon in zip(angles[::2], angles[1::2])
            )
            return (upper_left, upper_right, lower_right, lower_left), source
    return None, None


def _corner(path: Path, source: str, lat: float, lon: float) -> Corner:
    """One corner with its longitude wrapped into 0..360 east; latitude must be in -90..90."""
    if not -90.0 <= lat <= 90.0:
        raise LabelError(f"{path}: {source} corner latitude {lat} is outside -90..90")
    return Corner(lat=lat, lon=lon % 360.0)


# --- ISIS -------------------------------------------------------------------------------


def _read_isis(path: Path, text: str) -> ProductLabel:
    """Build the record from ISIS cube label text (the data itself is inside the cube)."""
    root = pvl.parse(text, str(path))
    cube = root.child("IsisCube")
    if cube is None:
        raise LabelError(f"{path}: no Object = IsisCube")
    instrument = _isis_value(path, cube, _ISIS_INSTRUMENT)
    if instrument.upper() != "OHRC":
        raise LabelError(f"{path}: not an OHRC label (InstrumentId {instrument})")
    values = {f.attr: _isis_value(path, cube, f) if f.isis else None for f in FIELDS}
    values["offset_bytes"] = _isis_value(path, cube, _ISIS_START_BYTE) - 1  # StartByte is 1-based
    values["data_type"] = _isis_data_type(path, cube)
    product_id = re.sub(r"_isis3?$", "", path.stem, flags=re.I)
    return _build(
        path,
        "isis",
        values,
        product_id=product_id,
        processing_level=_processing_level(path, None, product_id),
        corners=None,
        corners_source=None,
    )


def _isis_raw(path: Path, cube: pvl.PvlBlock, field: Field) -> _Raw | None:
    """A scalar keyword's text and unit; None when absent or holding the importer's -1."""
    found = cube.get(field.isis) if field.isis else None
    if found is None:
        return None
    if isinstance(found.value, tuple):
        raise LabelError(f"{path}: {field.isis} is a list, expected one value")
    if (
        field.kind in ("int", "float")
        and not field.required
        and _ISIS_DEFAULT.fullmatch(found.value.strip())
    ):
        return None
    return _Raw(found.value.strip(), found.unit)


def _isis_value(path: Path, cube: pvl.PvlBlock, field: Field) -> Any:
    """Read and convert one ISIS-only field."""
    return _convert(path, field, _isis_raw(path, cube, field), field.isis or "")


def _isis_data_type(path: Path, cube: pvl.PvlBlock) -> str:
    """The PDS4 name of the cube's pixel type (ISIS Type and ByteOrder)."""
    key = (
        _isis_value(path, cube, _ISIS_PIXEL_TYPE).lower(),
        _isis_value(path, cube, _ISIS_BYTE_ORDER).lower(),
    )
    if key not in _ISIS_PIXEL_TYPES:
        raise LabelError(f"{path}: Core/Pixels Type {key[0]} ByteOrder {key[1]} is not supported")
    return _ISIS_PIXEL_TYPES[key]


# --- shared -----------------------------------------------------------------------------


def _processing_level(path: Path, level: str | None, product_id: str) -> str:
    """ "raw" or "calibrated" from the label's processing_level, else from the product name."""
    if level is not None and level.lower() in _LEVELS:
        return _LEVELS[level.lower()]
    match = _PRODUCT_NAME_LEVEL.match(product_id)
    if match is None:
        raise LabelError(
            f"{path}: processing level unknown: processing_level is "
            f"{level or 'absent'!r} and {product_id!r} does not "
            f"follow ch2_ohr_<n><r|c>p_..."
        )
    return _NAME_LEVELS[match["level"].lower()]


def _build(path: Path, label_format: str, values: dict[str, Any], **extra: Any) -> ProductLabel:
    """Assemble the record, listing every optional field that is None in ``missing``."""
    if values["stop_utc"] < values["start_utc"]:
        raise LabelError(
            f"{path}: stop time {values['stop_utc']} is before start time {values['start_utc']}"
        )
    fields = {**values, **extra, "label_path": path, "label_format": label_format}
    missing = tuple(
        f.name
        for f in dataclasses.fields(ProductLabel)
        if f.name in fields and fields[f.name] is None
    )
    return ProductLabel(**fields, missing=missing)


def _convert(path: Path, field: Field, raw: _Raw | None, place: str) -> Any:
    """Parse a field's text and convert it to SI; None when absent (LabelError if required).

    ``place`` names the field in the label's own format for messages.
    """
    if raw is None or raw.text.lower() in _MISSING_TEXT:
        if field.required:
            raise LabelError(f"{path}: mandatory field {place} is missing")
        return None
    try:
        value = _PARSERS[field.kind](raw.text)
    except ValueError as error:
        raise LabelError(f"{path}: {place}: {raw.text!r} {error}") from None
    return _to_si(path, field, value, raw.unit, place) if field.quantity else value


def _to_si(path: Path, field: Field, value: float, unit: str | None, place: str) -> float:
    """Scale a number by the factor of its stated unit (line-time quirk: module docstring)."""
    factors = UNIT_FACTORS[field.quantity or ""]
    key = (unit or "").strip().lower()
    if key not in factors:
        raise LabelError(f"{path}: {place}: unknown unit {unit!r} (accepted: {', '.join(factors)})")
    if field.attr == "line_time_s" and key == "ms" and value > MS_AS_MICROSECONDS_ABOVE:
        key = "us"
    converted = value * factors[key]
    if not math.isfinite(converted):
        raise LabelError(f"{path}: {place}: {value:g} {unit} is out of range")
    return converted


def _display(xpath: str | None) -> str:
    """An XPath without the default namespace prefix, for messages."""
    return (xpath or "").replace("pds:", "")


def _parse_utc(text: str) -> datetime:
    """An ISO 8601 time (trailing Z or none: UTC) as a timezone-aware UTC datetime."""
    try:
        moment = datetime.fromisoformat(text)
    except ValueError:
        raise ValueError("is not an ISO 8601 date and time") from None
    return moment.replace(tzinfo=UTC) if moment.tzinfo is None else moment.astimezone(UTC)


def _parse_int(text: str) -> int:
    """A non-negative decimal integer below 2**63 (what a catalog stores)."""
    if not _INTEGER.fullmatch(text) or not 0 <= int(text) < INTEGER_LIMIT:
        raise ValueError("is not a non-negative integer below 2**63")
    return int(text)


def _parse_count(text: str) -> int:
    """A positive decimal integer below 2**63 (array sizes)."""
    if not _INTEGER.fullmatch(text) or not 1 <= int(text) < INTEGER_LIMIT:
        raise ValueError("is not a positive integer below 2**63")
    return int(text)


def _parse_float(text: str) -> float:
    """A finite decimal number (no nan, inf or underscores, which float() would accept)."""
    if not _NUMBER.fullmatch(text) or not math.isfinite(float(text)):
        raise ValueError("is not a number")
    return float(text)


def _parse_direction(text: str) -> str:
    """Orbit direction, lower-case: "ascending" or "descending"."""
    if text.lower() not in ("ascending", "descending"):
        raise ValueError("is neither Ascending nor Descending")
    return text.lower()


def _parse_md5(text: str) -> str:
    """An MD5 checksum as 32 lower-case hexadecimal digits."""
    if not _MD5.fullmatch(text.lower()):
        raise ValueError("is not an MD5 checksum (32 hexadecimal digits)")
    return text.lower()


def _parse_file_name(text: str) -> str:
    """A bare file name next to the label (no directories, so it cannot point elsewhere)."""
    bare = PurePosixPath(text).name == text == PureWindowsPath(text).name
    if not bare or text in (".", ".."):
        raise ValueError("is not a bare file name")
    return text


_PARSERS: dict[str, Callable[[str], Any]] = {
    "utc": _parse_utc,
    "int": _parse_int,
    "count": _parse_count,
    "float": _parse_float,
    "text": str,
    "direction": _parse_direction,
    "md5": _parse_md5,
    "file_name": _parse_file_name,
}
