"""Cameras from orbit and attitude files (``.oat``) against the real OHRC fixture.

The records are written from the fixture's own SPICE kernels (the states and attitude ALE's
ISD was made from, which spiceypy reproduces to 0.02 mm and 2e-16), every 512 ms from a few
records before the image to a few after it, with boresight points from that geometry; the
camera built from them must agree with the fixture ISD on the ground. Neither side uses
the module under test.
"""

from __future__ import annotations

import dataclasses
import re
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.camera import LinescanCamera, load_isd
from pipeline.camera.isd import parse_isd
from pipeline.camera.oat import CONVENTIONS, Convention, isd_from_oat
from pipeline.camera.oat_format import OatRecords, check_coverage, read_oat, read_oath, write_oat
from pipeline.camera.spice_kernels import loaded
from pipeline.camera.sun import sun_states
from pipeline.errors import CameraError
from pipeline.formats.label import Corner, ProductLabel
from pipeline.formats.pds4 import read_label
from pipeline.geometry.geodesy import xyz_to_lonlat
from pipeline.timeutil import utc_to_et
from tests.conftest import FIXTURES, ISD_FIXTURE, ISD_START
from tests.oat_support import ORBIT, SCALAR_FIRST_INTO, records_of, truth_records

ISIS_LABEL = FIXTURES / "ch2_ohr_nrp_20251109T1108358871_d_img_d18_isis.lbl"
FULL_LINES, FULL_SAMPLES = 101051, 12000
EXTRA_RECORDS = 4


@pytest.fixture(scope="module")
def reference() -> LinescanCamera:
    """The fixture ISD's camera at the image's full size."""
    isd = load_isd(ISD_FIXTURE)
    return LinescanCamera(
        dataclasses.replace(isd, image_lines=FULL_LINES, image_samples=FULL_SAMPLES)
    )


@pytest.fixture(scope="module")
def label(reference) -> ProductLabel:
    """The fixture's ISIS label at full size, with footprint corners from the ISD camera
    (the ISIS label has none)."""
    lon, lat, _ = xyz_to_lonlat(reference.footprint())
    corners = tuple(Corner(float(a), float(o)) for a, o in zip(lat, lon))
    return dataclasses.replace(
        read_label(ISIS_LABEL), lines=FULL_LINES, samples=FULL_SAMPLES, corners=corners
    )


@pytest.fixture(scope="module")
def truth(label) -> dict[str, np.ndarray | list]:
    """Records 512 ms apart from a few before the image to a few after it (fixture kernels)."""
    return truth_records(ISD_START, label.stop_utc, EXTRA_RECORDS)


def _records(truth, convention: Convention = SCALAR_FIRST_INTO, **changes) -> OatRecords:
    return records_of(truth, convention, **changes)


def _write(tmp_path: Path, records: OatRecords) -> Path:
    path = tmp_path / "ch2_ohr_nrp_20251109T1108358871_d_img_d18.oat"
    write_oat(path, records)
    return path


def _edit_line(path: Path, number: int, edit) -> None:
    lines = path.read_text().splitlines()
    lines[number - 1] = edit(lines[number - 1])
    path.write_text("\n".join(lines) + "\n")


# --- format -------------------------------------------------------------------------------


def test_fields_that_touch_are_read_by_their_columns(tmp_path, truth):
    path = _write(tmp_path, _records(truth))
    line = path.read_text().splitlines()[0]
    assert len(line) == 628
    assert line[14:22] == " 6282025"  # block length 628, then the year
    assert line[506:521].endswith(f"{ORBIT}") and " " not in line[510:521]  # range, orbit
    records = read_oat(path)
    assert len(records) == len(truth["utc"])
    assert records.utc == tuple(truth["utc"])
    assert records.block_length[0] == 628 and np.all(records.orbit == ORBIT)
    assert records.slant_range_m == pytest.approx(truth["slant_range_m"], abs=1.0)
    assert records.positions_m == pytest.approx(truth["positions_m"], abs=1e-3)
    assert records.velocities_m_s == pytest.approx(truth["velocities_m_s"], abs=1e-3)
    assert records.attitude == pytest.approx(truth["attitude"], abs=1e-10)
    assert records.boresight_lat_deg == pytest.approx(truth["boresight_lat_deg"], abs=1e-8)
    assert records.header is not None and records.header.records == len(records)


def test_header_is_read_and_earth_centred_files_are_refused(tmp_path, truth):
    path = _write(tmp_path, _records(truth))
    header = read_oath(path.with_suffix(".oath"))
    assert len(path.with_suffix(".oath").read_text().rstrip("\n")) == 201
    assert (header.project, header.mission_phase, header.record_length) == (
        "CHANDRAYAAN-2 MISSION",
        3,
        628,
    )
    assert (header.start_utc, header.end_utc) == (truth["utc"][0], truth["utc"][-1])
    earth = dataclasses.replace(header, mission_phase=1)
    write_oat(path, dataclasses.replace(_records(truth), header=earth))
    with pytest.raises(CameraError, match=r"\.oath: mission phase 1"):
        read_oat(path)


def test_short_record_is_refused_with_its_line(tmp_path, truth):
    path = _write(tmp_path, _records(truth))
    _edit_line(path, 5, lambda line: line[:300])
    with pytest.raises(CameraError, match=r"\.oat, line 5: short record, 300 characters"):
        read_oat(path)


@pytest.mark.parametrize(
    ("columns", "text", "message"),
    [
        ((506, 516), "       NaN", r"line 7: slant range is 'NaN', NaN"),
        ((202, 216), "   0.12x45678", r"line 7: attitude quaternion \[1\] is '0.12x45678', not a"),
        ((384, 398), " " * 14, r"line 7: sub-satellite longitude is blank"),
    ],
)
def test_bad_fields_are_refused_with_their_line(tmp_path, truth, columns, text, message):
    path = _write(tmp_path, _records(truth))
    a, b = columns
    _edit_line(path, 7, lambda line: line[:a] + f"{text:>{b - a}}" + line[b:])
    with pytest.raises(CameraError, match=message):
        read_oat(path)


def test_quaternions_must_be_of_unit_norm(tmp_path, truth):
    path = _write(tmp_path, _records(truth))
    _edit_line(path, 9, lambda line: line[:314] + f"{0.0:14.10f}" * 4 + line[370:])
    with pytest.raises(CameraError, match=r"line 9: lunar-fixed quaternion has norm 0\.000000"):
        read_oat(path)


@settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    edits=st.lists(
        st.tuples(
            st.integers(0, 40),
            st.integers(0, 640),
            st.sampled_from([*"0123456789 .-+eEnaN*\t", "", "99999"]),
        ),
        min_size=1,
        max_size=6,
    )
)
def test_damaged_files_are_read_or_refused(tmp_path, truth, edits):
    path = _write(tmp_path, _records(truth))
    lines = path.read_text().splitlines()
    for number, column, text in edits:
        line = lines[number % len(lines)]
        lines[number % len(lines)] = line[:column] + text + line[column + 1 :]
    path.write_text("\n".join(lines) + "\n")
    try:
        records = read_oat(path)
    except CameraError as error:
        assert str(path) in str(error)
    else:
        assert np.all(np.diff(records.et) > 0) and len(records) == len(lines)


def test_times_must_increase(tmp_path, truth):
    path = _write(tmp_path, _records(truth))
    lines = path.read_text().splitlines()
    lines[3], lines[4] = lines[4], lines[3]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(CameraError, match=r"line 5: time .* is not after the previous"):
        read_oat(path)


def test_a_gap_over_the_image_is_refused(tmp_path, truth):
    middle = len(truth["utc"]) // 2
    keep = [k for k in range(len(truth["utc"])) if not middle <= k < middle + 6]
    subset = {
        key: (np.asarray(v)[keep] if key != "utc" else [v[k] for k in keep])
        for key, v in truth.items()
    }
    records = read_oat(_write(tmp_path, _records(subset)))
    with loaded(()):
        start, stop = (utc_to_et(t) for t in (ISD_START, ISD_START + timedelta(seconds=15.58)))
    with pytest.raises(
        CameraError,
        match=rf"a gap of 3\.584 s over the image .* between line "
        rf"{middle} .* and line {middle + 1} ",
    ):
        check_coverage(records, start, stop)


def test_records_must_reach_both_ends_of_the_image(tmp_path, truth, label):
    late = {key: v[EXTRA_RECORDS + 2 :] for key, v in truth.items()}
    path = _write(tmp_path, _records(late))
    with pytest.raises(CameraError, match=r"line 1: the first record .* s after the start"):
        isd_from_oat(label, path)


# --- quaternion readings and the camera ---------------------------------------------------


@pytest.mark.parametrize("convention", CONVENTIONS, ids=lambda c: c.name)
def test_every_quaternion_reading_is_recognised(tmp_path, truth, label, reference, convention):
    isd, report = isd_from_oat(label, _write(tmp_path, _records(truth, convention)))
    assert report["quaternion_convention"] == convention.name
    misfit = report["misfit_m"]
    assert misfit["lunar_fixed"] < 0.01 and misfit["boresight"] < 0.5
    # The lower corners lie past the tables' end (label line time x lines > stop - start),
    # where both cameras extrapolate their last interval.
    assert misfit["corners"] < 1.0
    others = [v for k, v in report["candidates"].items() if k != convention.name]
    # The lunar-fixed rotation tells the readings apart; the attitude alone less clearly,
    # as the fixture's attitude turns by 176 degrees (almost its own inverse).
    assert all(v["lunar_fixed"] > 1000e3 for v in others)
    assert all(max(v["boresight"], v["corners"]) > 1e3 for v in others)
    assert report["records"] == len(truth["utc"])
    assert report["oath"] and report["line_time_source"] == "label"
    built = LinescanCamera(parse_isd(isd))
    lines, samples = np.meshgrid(np.linspace(0, FULL_LINES, 41), np.linspace(0, FULL_SAMPLES, 7))
    ours = built.image_to_ground(lines.ravel(), samples.ravel())
    theirs = reference.image_to_ground(lines.ravel(), samples.ravel())
    apart = np.linalg.norm(ours - theirs, axis=1)
    assert np.max(apart) < 1.0
    # Within the tables the records' 512 ms attitude sampling is all that differs.
    in_tables = reference.time(lines.ravel()) <= reference.isd.positions.times[-1] - (
        reference.isd.center_ephemeris_time
    )
    assert np.max(apart[in_tables]) < 0.3


def test_a_label_without_corners_is_checked_by_the_boresight_points(tmp_path, truth, label):
    reading = Convention(scalar_first=False, into_frame=False)
    _, report = isd_from_oat(
        dataclasses.replace(label, corners=None), _write(tmp_path, _records(truth, reading))
    )
    assert report["quaternion_convention"] == reading.name
    assert report["misfit_m"]["corners"] is None
    assert report["records_in_image"] == 30  # 15.58 s at 512 ms
    assert report["record_interval_s"] == pytest.approx(0.512, abs=1e-6)


def test_garbage_quaternions_are_refused_with_the_figures(tmp_path, truth, label):
    rng = np.random.default_rng(7)
    noise = rng.normal(size=(len(truth["utc"]), 4))
    records = _records(truth, attitude=noise / np.linalg.norm(noise, axis=1, keepdims=True))
    with pytest.raises(CameraError) as error:
        isd_from_oat(label, _write(tmp_path, records))
    message = str(error.value)
    assert "no reading of the quaternions fits within 1.000 km" in message
    assert message.count("boresight") == 5
    right = re.search(
        r"scalar first, J2000 to frame: lunar-fixed 0\.000 km, boresight "
        r"([\d.]+) km, corners ([\d.]+) km",
        message,
    )
    assert right and min(float(right[1]), float(right[2])) > 1.0


def test_the_sun_without_kernels_matches_the_isd():
    isd = load_isd(ISD_FIXTURE)
    sun = sun_states(isd.sun.times)
    cosine = np.sum(sun.positions * isd.sun.positions, axis=1) / (
        np.linalg.norm(sun.positions, axis=1) * np.linalg.norm(isd.sun.positions, axis=1)
    )
    assert np.degrees(np.arccos(np.min(cosine))) * 3600 < 0.1  # arcsec
    assert np.linalg.norm(sun.positions, axis=1) == pytest.approx(
        np.linalg.norm(isd.sun.positions, axis=1), abs=50e3
    )
    assert sun.velocities == pytest.approx(isd.sun.velocities, abs=10.0)
