"""Fuzzing the product readers with mutated real files (read in place from the
repository's fixtures): PDS4 labels with elements deleted, duplicated, renamed or given
other text or units, ISIS labels with lines dropped, repeated or rewritten, ISDs with keys
deleted and values of other types, and all of them truncated or sprinkled with garbage bytes. Every
single edit of a kind is tried in turn (a sweep), then Hypothesis combines several with
byte damage. The readers either return a record that keeps their documented conventions
or raise their documented error (LabelError, CameraError); nothing else may escape, and a
label that never closes its quote is refused in linear time."""

from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import math
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from lxml import etree

from pipeline.camera.isd import load_isd, parse_isd
from pipeline.errors import CameraError, LabelError
from pipeline.formats.label import ProductLabel
from pipeline.formats.pds4 import read_label

FUZZ = settings(
    max_examples=100,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
PDS4_LABELS = (
    "ch2_ohr_ncp_20240229T0921593215_d_img_d18.xml",
    "ch2_ohr_ncp_20240316T2008014680_d_img_d18.xml",
)
ISIS_LABELS = (
    "ch2_ohr_nrp_20200827T0226453039_d_img_d18_isis3.lbl",
    "ch2_ohr_nrp_20251109T1108358871_d_img_d18_isis.lbl",
)
ISD = "ch2_ohr_nrp_20251109T1108358871_d_img_d18_isd.json"

ODD_WORDS = [
    "",
    "-1",
    "1e308",
    "-1e308",
    "nan",
    "2024-13-45T99:99:99Z",
    "3000-01-01T00:00:00Z",
    "..",
    "99999999999999999999999",
    "9" * 400,
    "NA",
    "0",
    "1e309",
    "1_000",
    "1,5",
    "2024-03-16T20:08:01.4680",
    "Ascending",
    "../../etc/passwd",
]
"""Odd element texts, the likeliest to break a reader first (the sweep takes ten)."""
ODD_TEXT = st.one_of(
    st.sampled_from(
        [
            *ODD_WORDS,
            " ",
            "N/A",
            "-1.0",
            "-0",
            "-1e309",
            "inf",
            "0x1F",
            "12:00",
            "a/b.img",
            ".",
            "\u00e9\u00e8",
            "<![CDATA[x]]>",
            "1e-320",
        ]
    ),
    st.text(max_size=30),
)
UNITS = st.one_of(
    st.sampled_from(
        [
            "ms",
            "s",
            "us",
            "km",
            "m",
            "mm",
            "deg",
            "rad",
            "byte",
            "m/pixel",
            "",
            "MS",
            "furlong",
            "ms ms",
        ]
    ),
    st.text(max_size=8),
)
ODD_JSON = [
    None,
    True,
    0,
    -1,
    10**400,
    1e308,
    -1e308,
    "1.5",
    "",
    [],
    {},
    [[]],
    {"radial": {}},
    [float("nan")],
]
JSON_VALUES = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(),
        st.floats(allow_nan=True),
        st.sampled_from([*ODD_JSON, 2**70, "km"]),
        st.text(max_size=10),
    ),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=3)
    ),
    max_leaves=8,
)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder for the mutated files (one per example, overwritten)."""
    return tmp_path_factory.mktemp("fuzz")


# Byte-level damage, shared by every format ------------------------------------------------


@st.composite
def damaged(draw: st.DrawFn, data: bytes) -> bytes:
    """``data`` possibly truncated, with garbage bytes inserted or bytes overwritten."""
    kind = draw(st.sampled_from(["none", "truncate", "insert", "overwrite"]))
    if kind == "none" or not data:
        return data
    at = draw(st.integers(0, len(data) - 1))
    if kind == "truncate":
        return data[:at]
    garbage = draw(st.binary(min_size=1, max_size=16))
    return data[:at] + garbage + data[at + (len(garbage) if kind == "overwrite" else 0) :]


def check_label(label: ProductLabel) -> None:
    """The conventions every record read from a label keeps (``pipeline.formats.label``)."""
    assert label.lines >= 1 and label.samples >= 1 and label.offset_bytes >= 0
    assert label.stop_utc >= label.start_utc
    assert label.processing_level in ("raw", "calibrated")
    for corner in label.corners or ():
        assert -90 <= corner.lat <= 90 and 0 <= corner.lon <= 360
    for field in dataclasses.fields(label):
        value = getattr(label, field.name)
        assert not isinstance(value, float) or math.isfinite(value), field.name
    if label.file_name is not None:
        assert "/" not in label.file_name and label.file_name not in (".", "..")


def read_or_refuse(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` and read it as a label: a good record or LabelError."""
    path.write_bytes(data)
    try:
        label = read_label(path)
    except LabelError as exc:
        assert str(path) in str(exc)  # the message names the file
        return
    check_label(label)


# PDS4 ------------------------------------------------------------------------------------


@st.composite
def mutated_pds4(draw: st.DrawFn, fixtures: Path) -> bytes:
    """A real PDS4 label after one to four element mutations, then possibly damaged."""
    root = etree.parse(str(fixtures / draw(st.sampled_from(PDS4_LABELS)))).getroot()
    for _ in range(draw(st.integers(1, 4))):
        elements = [e for e in root.iter() if isinstance(e.tag, str) and e is not root]
        if not elements:
            break
        element = draw(st.sampled_from(elements))
        action = draw(st.sampled_from(["delete", "duplicate", "text", "unit", "rename", "empty"]))
        if action == "delete":
            element.getparent().remove(element)
        elif action == "duplicate":
            element.addnext(copy.deepcopy(element))
        elif action == "text":
            element.text = draw(ODD_TEXT.filter(_xml_safe))
        elif action == "unit":
            element.set("unit", draw(UNITS.filter(_xml_safe)))
        elif action == "rename":
            element.tag = draw(st.sampled_from([e.tag for e in elements]))
        else:
            element.clear()
    return draw(damaged(etree.tostring(root, xml_declaration=True, encoding="UTF-8")))


def _xml_safe(text: str) -> bool:
    """Whether lxml accepts ``text`` as element text or attribute value."""
    try:
        etree.Element("x").text = text
    except ValueError:
        return False
    return True


def test_every_single_pds4_edit_gives_a_label_or_a_label_error(fixtures_dir: Path, scratch: Path):
    """Each element deleted and duplicated; each leaf given another unit and odd texts."""
    tree = etree.parse(str(fixtures_dir / PDS4_LABELS[0]))
    elements = [e for e in tree.getroot().iter() if isinstance(e.tag, str)]
    for index, element in enumerate(elements[1:], 1):
        leaf = len(element) == 0
        for edit in ["delete", "duplicate", *(["unit", *ODD_WORDS[:10]] if leaf else [])]:
            root = copy.deepcopy(tree.getroot())
            edited = [e for e in root.iter() if isinstance(e.tag, str)][index]
            if edit == "delete":
                edited.getparent().remove(edited)
            elif edit == "duplicate":
                edited.addnext(copy.deepcopy(edited))
            elif edit == "unit":
                edited.set("unit", "furlong")
            else:
                edited.text = edit
            read_or_refuse(scratch / "label.xml", etree.tostring(root))


@FUZZ
@given(data=st.data())
def test_mutated_pds4_labels_give_a_label_or_a_label_error(
    data: st.DataObject, fixtures_dir: Path, scratch: Path
):
    read_or_refuse(scratch / "label.xml", data.draw(mutated_pds4(fixtures_dir)))


# ISIS ------------------------------------------------------------------------------------


@st.composite
def mutated_isis(draw: st.DrawFn, fixtures: Path) -> bytes:
    """A real ISIS cube label with lines dropped, repeated or rewritten, then damaged."""
    lines = (
        (fixtures / draw(st.sampled_from(ISIS_LABELS))).read_text(encoding="latin-1").splitlines()
    )
    for _ in range(draw(st.integers(1, 4))):
        at = draw(st.integers(0, len(lines) - 1))
        action = draw(st.sampled_from(["delete", "duplicate", "value", "unit", "insert"]))
        keyword = lines[at].partition("=")[0]
        if action == "delete":
            del lines[at]
        elif action == "duplicate":
            lines.insert(at, lines[at])
        elif action == "value":
            lines[at] = f"{keyword}= {draw(ODD_TEXT)}"
        elif action == "unit":
            lines[at] = f"{lines[at]} <{draw(UNITS)}>"
        else:
            lines.insert(
                at,
                draw(
                    st.sampled_from(
                        [
                            "End_Group",
                            "End_Object",
                            "End",
                            "Group = X",
                            "Object = Y",
                            "= 3",
                            '"',
                            "(1, 2",
                            "A = (",
                            "B = -",
                        ]
                    )
                ),
            )
    return draw(damaged("\n".join(lines).encode("latin-1", "replace")))


def test_every_single_isis_edit_gives_a_label_or_a_label_error(fixtures_dir: Path, scratch: Path):
    lines = (fixtures_dir / ISIS_LABELS[0]).read_text(encoding="latin-1").splitlines()
    edits = ["delete", '"', "1e309 <furlong>"]  # Hypothesis below tries the other kinds
    for at, edit in itertools.product(range(len(lines)), edits):
        edited = list(lines)
        if edit == "delete":
            del edited[at]
        elif edit == "duplicate":
            edited.insert(at, edited[at])
        else:
            edited[at] = f"{edited[at].partition('=')[0]}= {edit}"
        read_or_refuse(scratch / "label_isis.lbl", "\n".join(edited).encode("latin-1"))


def test_an_unterminated_isis_value_is_refused_in_linear_time(scratch: Path):
    lines = (
        ["Object = IsisCube", '  Name = "never closed']
        + [f"  Keyword{i} = {i}" for i in range(40_000)]
        + ["End_Object", "End"]
    )
    path = scratch / "long_isis.lbl"
    path.write_text("\n".join(lines))
    started = time.monotonic()
    with pytest.raises(LabelError, match="line 2: value of Name never ends"):
        read_label(path)
    assert time.monotonic() - started < 5  # 0.6 MB: quadratic joining took minutes


@FUZZ
@given(data=st.data())
def test_mutated_isis_labels_give_a_label_or_a_label_error(
    data: st.DataObject, fixtures_dir: Path, scratch: Path
):
    read_or_refuse(scratch / "label_isis.lbl", data.draw(mutated_isis(fixtures_dir)))


# ISD -------------------------------------------------------------------------------------


def _places(node: Any, deepest: int, depth: int = 0) -> list[tuple[int, Any, Any]]:
    """(depth, container, key or index) of every value inside ``node`` down to ``deepest``."""
    items = (
        node.items()
        if isinstance(node, dict)
        else enumerate(node)
        if isinstance(node, list)
        else ()
    )
    places = []
    for key, value in items:
        places.append((depth, node, key))
        if depth < deepest:
            places += _places(value, deepest, depth + 1)
    return places


@st.composite
def mutated_isd(draw: st.DrawFn, original: dict) -> bytes:
    """The real ISD with one to four values deleted, retyped, scaled or cut, then damaged."""
    isd = copy.deepcopy(original)
    for _ in range(draw(st.integers(1, 4))):
        deepest = draw(st.sampled_from([0, 1, 2, 3]))  # the shallow keys as often as not
        places = _places(isd, deepest)
        if not places:
            break
        _, container, key = draw(st.sampled_from(places))
        action = draw(st.sampled_from(["delete", "value", "scale", "cut"]))
        value = container[key]
        if action == "delete":
            del container[key]
        elif action == "value":
            container[key] = draw(JSON_VALUES)
        elif action == "scale" and isinstance(value, (int, float)) and not isinstance(value, bool):
            container[key] = value * draw(st.sampled_from([0, -1, 1e300, 1e-300, 1.0001]))
        elif isinstance(value, list):
            container[key] = value[: draw(st.integers(0, len(value)))]
    return draw(damaged(json.dumps(isd).encode()))


def test_every_single_isd_edit_gives_a_camera_or_a_camera_error(fixtures_dir: Path):
    """Each key of the ISD and of its objects deleted or given each odd value in turn
    (validated from the decoded JSON: ``load_isd`` adds only the file reading)."""
    original = json.loads((fixtures_dir / ISD).read_text())
    for key in original:
        inner = list(original[key]) if isinstance(original[key], dict) else []
        for sub, value in itertools.product([None, *inner], ["delete", *ODD_JSON]):
            isd = dict(original)  # copies of the edited levels only
            container, place = isd, key
            if sub is not None:
                container, place = dict(original[key]), sub
                isd[key] = container
            if value == "delete":
                del container[place]
            else:
                container[place] = value
            try:
                parse_isd(isd)
            except CameraError:
                pass


def load_or_refuse(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` and load it as an ISD: a valid camera or CameraError."""
    path.write_bytes(data)
    try:
        isd = load_isd(path)
    except CameraError as exc:
        assert str(path) in str(exc)
        return
    assert isd.image_lines >= 1 and isd.image_samples >= 1 and isd.radius_m > 0
    assert len(isd.positions.times) >= 2 and len(isd.pointing.times) >= 2


@FUZZ
@given(data=st.data())
def test_mutated_isds_give_a_camera_or_a_camera_error(
    data: st.DataObject, fixtures_dir: Path, scratch: Path
):
    original = json.loads((fixtures_dir / ISD).read_text())
    load_or_refuse(scratch / "camera.json", data.draw(mutated_isd(original)))
