"""Reading real OHRC labels (PDS4 XML and ISIS cube labels) and rejecting bad ones."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from lxml import etree

from pipeline.errors import LabelError
from pipeline.formats import pvl
from pipeline.formats.label import Corner
from pipeline.formats.pds4 import read_label

MARCH = "ch2_ohr_ncp_20240316T2008014680_d_img_d18"
FEBRUARY = "ch2_ohr_ncp_20240229T0921593215_d_img_d18"
ISIS_2025 = "ch2_ohr_nrp_20251109T1108358871_d_img_d18_isis.lbl"
ISIS_2020 = "ch2_ohr_nrp_20200827T0226453039_d_img_d18_isis3.lbl"
PARAMS = "pds:Observation_Area/pds:Mission_Area/isda:Product_Parameters/isda:"
GEOMETRY = "pds:Observation_Area/pds:Mission_Area/isda:Geometry_Parameters/isda:"
START = "pds:Observation_Area/pds:Time_Coordinates/pds:start_date_time"
LINE_TIME_S = 162.1e-6
ANGLE_FIELDS = (
    "roll_deg",
    "pitch_deg",
    "yaw_deg",
    "sun_azimuth_deg",
    "sun_elevation_deg",
    "solar_incidence_deg",
)


def test_march_2024_label_fields(fixtures_dir: Path) -> None:
    label = read_label(fixtures_dir / f"{MARCH}.xml")
    assert label.product_id == MARCH
    assert label.label_format == "pds4"
    assert label.processing_level == "calibrated"
    assert label.start_utc == datetime(2024, 3, 16, 20, 8, 1, 468000, tzinfo=UTC)
    assert label.stop_utc == datetime(2024, 3, 16, 20, 8, 17, 430400, tzinfo=UTC)
    assert (label.lines, label.samples) == (101074, 12000)
    assert (label.data_type, label.offset_bytes) == ("UnsignedByte", 0)
    assert label.file_name == f"{MARCH}.img"
    assert label.image_path == fixtures_dir / f"{MARCH}.img"
    assert label.file_size == 1212888000 == label.lines * label.samples
    assert label.md5 == "59e4ccaf833554f01daad2bab3828b53"
    assert label.orbit_number == 20323
    assert label.line_time_s == pytest.approx(LINE_TIME_S, rel=1e-12)
    assert label.detector_pixel_width_m == pytest.approx(5.2e-6, rel=1e-12)
    assert label.focal_length_m == pytest.approx(2.08, rel=1e-12)
    assert label.altitude_m == pytest.approx(76940.0, rel=1e-12)
    assert label.pixel_resolution_m == pytest.approx(0.20)
    assert (label.roll_deg, label.pitch_deg, label.yaw_deg) == (1.148114, 32.999214, 0.004525)
    assert label.sun_azimuth_deg == 59.899440
    assert label.sun_elevation_deg == 2.031766
    assert label.solar_incidence_deg == 87.968234
    assert label.orbit_direction == "ascending"
    assert (label.projection, label.area) == ("Polar stereographic", "South Pole")
    assert label.job_id == "OHRXXD18CHO2033202NNNN24077121755300_V3_1"
    assert label.corners_source == "refined"
    assert label.corners == (
        Corner(-85.907571, 34.330103),
        Corner(-85.934206, 33.066466),
        Corner(-85.117078, 30.211200),
        Corner(-85.095173, 31.275579),
    )
    assert label.missing == ()


def test_february_2024_label_fields(fixtures_dir: Path) -> None:
    label = read_label(fixtures_dir / f"{FEBRUARY}.xml")
    assert label.product_id == FEBRUARY
    assert (label.lines, label.samples) == (4000, 3000)  # edited axes of the ISIS test label
    assert label.file_size == 1212888000  # still the full product's size
    assert label.start_utc == datetime(2024, 2, 29, 9, 21, 59, 321500, tzinfo=UTC)
    assert label.stop_utc == datetime(2024, 2, 29, 9, 22, 15, 705200, tzinfo=UTC)
    assert label.orbit_number == 20120
    assert label.line_time_s == pytest.approx(LINE_TIME_S, rel=1e-12)
    assert label.altitude_m == pytest.approx(91210.0, rel=1e-12)
    assert label.pixel_resolution_m == pytest.approx(0.23)
    assert (label.roll_deg, label.pitch_deg, label.yaw_deg) == (-24.589199, -11.900772, -0.045955)
    assert (label.sun_azimuth_deg, label.sun_elevation_deg) == (253.986347, -0.027513)
    assert label.orbit_direction == "descending"
    assert label.md5 == "6b7f8d489fbc9a1899a49c20d6c0a725"
    assert label.job_id == "OHRXXD18CHO2012702NNNN24060200055380_V6_1_00"
    assert label.corners == (
        Corner(-85.086985, 31.591745),
        Corner(-85.129545, 32.859870),
        Corner(-85.908155, 28.763498),
        Corner(-85.857953, 27.309084),
    )


def test_isis_2025_label(fixtures_dir: Path) -> None:
    label = read_label(fixtures_dir / ISIS_2025)
    assert label.product_id == "ch2_ohr_nrp_20251109T1108358871_d_img_d18"
    assert (label.label_format, label.processing_level) == ("isis", "raw")
    assert label.start_utc == datetime(2025, 11, 9, 11, 8, 35, 887100, tzinfo=UTC)
    assert label.stop_utc == datetime(2025, 11, 9, 11, 8, 51, 468900, tzinfo=UTC)
    assert (label.lines, label.samples, label.data_type) == (100, 100, "UnsignedByte")
    assert label.offset_bytes == 65536
    assert (label.file_name, label.file_size, label.md5, label.corners) == (None,) * 4
    assert label.line_time_s == pytest.approx(1.621e-4, rel=1e-12)
    assert label.orbit_number == 27705
    assert label.detector_pixel_width_m == pytest.approx(5.2e-6, rel=1e-12)
    assert label.focal_length_m == pytest.approx(2.08, rel=1e-12)
    assert label.altitude_m == pytest.approx(90440.0, rel=1e-12)
    assert label.pixel_resolution_m == 0.23
    assert (label.roll_deg, label.pitch_deg, label.yaw_deg) == (0.942839, -21.453036, 0.001164)
    assert (label.sun_azimuth_deg, label.sun_elevation_deg) == (290.705827, 3.657843)
    assert label.solar_incidence_deg == 86.342157
    assert (label.orbit_direction, label.area) == ("descending", "South Pole")
    assert label.job_id == "OHRXXD18CHO2771202NNNN25314004705287_V1_0_00"
    assert label.missing == ("file_name", "file_size", "md5", "corners", "corners_source")


def test_isis_2020_label_importer_defaults_are_missing(fixtures_dir: Path) -> None:
    label = read_label(fixtures_dir / ISIS_2020)
    assert (label.lines, label.samples) == (101075, 12000)
    assert label.start_utc == datetime(2020, 8, 27, 2, 26, 45, 303900, tzinfo=UTC)
    assert label.altitude_m == pytest.approx(92774.37229886651, rel=1e-12)
    assert label.orbit_number == 4488
    for name in ANGLE_FIELDS:
        assert getattr(label, name) is None
        assert name in label.missing
    assert (label.projection, label.area) == (None, None)  # "NA" in the label
    assert {"projection", "area"} <= set(label.missing)


def test_line_time_in_milliseconds_is_not_rescaled(
    fixtures_dir: Path, tmp_path: Path, edit_label
) -> None:
    path = edit_label(
        fixtures_dir / f"{MARCH}.xml",
        tmp_path / "label.xml",
        {PARAMS + "line_exposure_duration": "0.1621"},
    )
    assert read_label(path).line_time_s == pytest.approx(LINE_TIME_S, rel=1e-12)


def test_units_come_from_the_unit_attribute(fixtures_dir: Path, tmp_path: Path) -> None:
    text = (fixtures_dir / f"{MARCH}.xml").read_text()
    text = text.replace('spacecraft_altitude unit="km">76.94', 'spacecraft_altitude unit="m">76940')
    text = text.replace('focal_length unit="mm">2080', 'focal_length unit="m">2.08')
    (tmp_path / "label.xml").write_text(text)
    label = read_label(tmp_path / "label.xml")
    assert label.altitude_m == 76940.0
    assert label.focal_length_m == 2.08


def test_system_corners_when_refined_are_absent(
    fixtures_dir: Path, tmp_path: Path, edit_label
) -> None:
    path = edit_label(
        fixtures_dir / f"{FEBRUARY}.xml",
        tmp_path / "label.xml",
        {
            GEOMETRY + "Refined_Corner_Coordinates": None,
            GEOMETRY + "System_Level_Coordinates/isda:upper_left_longitude": "-10.5",
        },
    )
    label = read_label(path)
    assert label.corners_source == "system"
    assert label.corners is not None
    assert label.corners[0] == Corner(-85.086985, 349.5)  # wrapped to 0..360 east


def test_no_corners_is_missing(fixtures_dir: Path, tmp_path: Path, edit_label) -> None:
    path = edit_label(
        fixtures_dir / f"{MARCH}.xml",
        tmp_path / "label.xml",
        {"pds:Observation_Area/pds:Mission_Area/isda:Geometry_Parameters": None},
    )
    label = read_label(path)
    assert (label.corners, label.corners_source) == (None, None)
    assert label.missing == ("corners", "corners_source")


def test_missing_optional_fields_are_listed(fixtures_dir: Path, tmp_path: Path, edit_label) -> None:
    path = edit_label(
        fixtures_dir / f"{MARCH}.xml",
        tmp_path / "label.xml",
        {
            PARAMS + "roll": None,
            PARAMS + "sun_azimuth": None,
            PARAMS + "area": "NA",
            "pds:File_Area_Observational/pds:File/pds:md5_checksum": None,
        },
    )
    label = read_label(path)
    assert (label.roll_deg, label.sun_azimuth_deg, label.area, label.md5) == (None,) * 4
    assert label.missing == ("md5", "roll_deg", "sun_azimuth_deg", "area")
    assert label.pitch_deg == 32.999214


@pytest.mark.parametrize(
    ("level", "expected"), [("Raw", "raw"), ("Calibrated", "calibrated"), (None, "calibrated")]
)
def test_processing_level(
    fixtures_dir: Path, tmp_path: Path, edit_label, level: str | None, expected: str
) -> None:
    path = edit_label(
        fixtures_dir / f"{MARCH}.xml",
        tmp_path / "label.xml",
        {"pds:Observation_Area/pds:Primary_Result_Summary/pds:processing_level": level},
    )
    assert read_label(path).processing_level == expected  # None: from the "ncp" file name


def test_product_id_without_matching_file_name(
    fixtures_dir: Path, tmp_path: Path, edit_label
) -> None:
    path = edit_label(
        fixtures_dir / f"{MARCH}.xml",
        tmp_path / "label.xml",
        {"pds:File_Area_Observational/pds:File/pds:file_name": "other.img"},
    )
    assert read_label(path).product_id == "ch2_ohr_ncp_20240316t2008014680_d_img_d18"


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("edits", "message"),
    [
        (
            {START: None},
            r"mandatory field Observation_Area/Time_Coordinates/start_date_time "
            r"is missing",
        ),
        ({START: "yesterday"}, r"start_date_time: 'yesterday' is not an ISO 8601"),
        ({PARAMS + "roll": "1.2.3"}, r"isda:roll: '1.2.3' is not a number"),
        ({PARAMS + "pitch": "nan"}, r"isda:pitch: 'nan' is not a number"),
        (
            {PARAMS + "imaging_orbit_number": "20323a"},
            r"imaging_orbit_number: '20323a' is not a "
            r"non-negative integer",
        ),
        (
            {"pds:File_Area_Observational/pds:Array_2D_Image/pds:Axis_Array[1]/pds:elements": "0"},
            r"Axis_Array\[normalize-space\(axis_name\)='Line'\]/elements: '0' is not a positive",
        ),
        (
            {"pds:File_Area_Observational/pds:Array_2D_Image/pds:Axis_Array[2]": None},
            r"mandatory field .*'Sample'.* is missing",
        ),
        (
            {"pds:File_Area_Observational/pds:Array_2D_Image/pds:Element_Array": None},
            r"mandatory field .*Element_Array/data_type is missing",
        ),
        (
            {PARAMS + "orbit_limb_direction": "Sideways"},
            r"orbit_limb_direction: 'Sideways' is "
            r"neither Ascending nor Descending",
        ),
        (
            {"pds:File_Area_Observational/pds:File/pds:file_name": "../x.img"},
            r"file_name: '../x.img' is not a bare file name",
        ),
        ({"pds:File_Area_Observational/pds:File/pds:md5_checksum": "xyz"}, r"not an MD5 checksum"),
        (
            {
                "pds:Observation_Area/pds:Time_Coordinates/pds:stop_date_time": (
                    "2024-03-16T20:00:00Z"
                )
            },
            r"stop time .* is before start time",
        ),
        (
            {
                "pds:File_Area_Observational/pds:Array_2D_Image/pds:Axis_Array[1]"
                "/pds:sequence_number": "2"
            },
            r"Axis_Array Line has sequence_number 2",
        ),
    ],
)
def test_bad_pds4_fields(
    fixtures_dir: Path, tmp_path: Path, edit_label, edits: dict, message: str
) -> None:
    path = edit_label(fixtures_dir / f"{MARCH}.xml", tmp_path / "bad.xml", edits)
    with pytest.raises(LabelError, match=message) as caught:
        read_label(path)
    assert str(path) in str(caught.value)


def test_bad_unit(fixtures_dir: Path, tmp_path: Path) -> None:
    text = (
        (fixtures_dir / f"{MARCH}.xml")
        .read_text()
        .replace('altitude unit="km"', 'altitude unit="furlong"')
    )
    path = _write(tmp_path / "bad.xml", text)
    with pytest.raises(
        LabelError,
        match=r"bad.xml: .*isda:spacecraft_altitude: unknown unit "
        r"'furlong'",
    ):
        read_label(path)


def test_missing_unit(fixtures_dir: Path, tmp_path: Path) -> None:
    text = (
        (fixtures_dir / f"{MARCH}.xml").read_text().replace('<isda:roll unit="deg">', "<isda:roll>")
    )
    with pytest.raises(LabelError, match=r"isda:roll: unknown unit None"):
        read_label(_write(tmp_path / "bad.xml", text))


def test_malformed_xml(fixtures_dir: Path, tmp_path: Path) -> None:
    text = (fixtures_dir / f"{MARCH}.xml").read_text().replace("</Time_Coordinates>", "")
    with pytest.raises(LabelError, match=r"bad.xml: malformed XML"):
        read_label(_write(tmp_path / "bad.xml", text))


def test_other_instrument(fixtures_dir: Path, tmp_path: Path) -> None:
    text = (fixtures_dir / f"{MARCH}.xml").read_text()
    text = text.replace("ch2_cho.ohr:", "ch2_cho.tmc:").replace("ch2_ohr_ncp", "ch2_tmc_nca")
    text = text.replace("orbiter high resolution camera", "terrain mapping camera 2")
    with pytest.raises(
        LabelError,
        match=r"not an OHRC label \(instrument terrain mapping "
        r"camera 2",
    ):
        read_label(_write(tmp_path / "tmc.xml", text))


def test_not_product_observational(fixtures_dir: Path, tmp_path: Path) -> None:
    text = (
        (fixtures_dir / f"{MARCH}.xml")
        .read_text()
        .replace("Product_Observational", "Product_Browse")
    )
    with pytest.raises(
        LabelError,
        match=r"root element is .*Product_Browse.*, not a PDS4 "
        r"Product_Observational",
    ):
        read_label(_write(tmp_path / "browse.xml", text))


def test_xml_of_another_namespace(tmp_path: Path) -> None:
    path = _write(tmp_path / "other.xml", "<Product_Observational><a/></Product_Observational>")
    with pytest.raises(LabelError, match=r"root element is 'Product_Observational', not"):
        read_label(path)


def test_missing_and_unknown_files(tmp_path: Path) -> None:
    with pytest.raises(LabelError, match=r"nothing.xml: cannot read label"):
        read_label(tmp_path / "nothing.xml")
    with pytest.raises(LabelError, match=r"neither a PDS4 XML label nor an ISIS cube label"):
        read_label(_write(tmp_path / "notes.txt", "PDS_VERSION_ID = PDS3\n"))


def test_isis_other_instrument(fixtures_dir: Path, tmp_path: Path) -> None:
    text = (
        (fixtures_dir / ISIS_2025)
        .read_text()
        .replace("InstrumentId         = OHRC", "InstrumentId         = TMC2")
    )
    with pytest.raises(LabelError, match=r"not an OHRC label \(InstrumentId TMC2\)"):
        read_label(_write(tmp_path / "tmc_isis.lbl", text))


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            "    StartTime            = 2025-11-09T11:08:35.8871\n",
            "",
            r"mandatory field Instrument/StartTime is missing",
        ),
        (
            "Roll                   = 0.942839",
            "Roll = zero",
            r"Archive/Roll: 'zero' is not a number",
        ),
        (
            "0.1621 <ms>",
            "0.1621 <fortnights>",
            r"Instrument/LineExposureDuration: unknown unit "
            r"'fortnights'",
        ),
        ("      Type       = UnsignedByte\n", "", r"mandatory field Core/Pixels/Type is missing"),
        (
            "  End_Group\n\n  Group = Archive",
            "\n  Group = Archive",
            r"line 88: End_Object does not close an open object",
        ),
        ("  Group = BandBin", "End\n  Group = BandBin", r"object 'IsisCube' is never closed"),
        ("      Lines   = 100", "      Lines   = (100, 200)", r"Core/Dimensions/Lines is a list"),
    ],
)
def test_bad_isis_labels(
    fixtures_dir: Path, tmp_path: Path, old: str, new: str, message: str
) -> None:
    text = (fixtures_dir / ISIS_2025).read_text()
    assert old in text
    path = _write(tmp_path / ISIS_2025, text.replace(old, new, 1))
    with pytest.raises(LabelError, match=message) as caught:
        read_label(path)
    assert str(path) in str(caught.value)


def test_pvl_values() -> None:
    text = """Object = IsisCube
  Group = A
    Number  = 0.1621 <ms>
    Quoted  = "Polar stereographic"
    Wrapped = $base/dems/ldem_radius-
              _pad.cub
    Listed  = (Table,
               $k/ck/ch2_att_03-
               Dec2025_v1.bc, "a, b")
    Blank   =
      7
  End_Group
End_Object
End
binary \x00 data after the label"""
    group = pvl.parse(text, "t.lbl").child("isiscube").child("A")
    assert group.get("number") == pvl.PvlValue("0.1621", "ms")
    assert group.get("Quoted") == pvl.PvlValue("Polar stereographic")
    assert group.get("Wrapped") == pvl.PvlValue("$base/dems/ldem_radius_pad.cub")
    assert group.get("Listed") == pvl.PvlValue(("Table", "$k/ck/ch2_att_03Dec2025_v1.bc", "a, b"))
    assert group.get("Blank") == pvl.PvlValue("7")
    assert group.get("Absent") is None


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("Object = A\nEnd_Group\n", r"line 2: End_Group does not close an open group"),
        ("Object = A\n  Key = (1, 2\n", r"line 2: value of Key never ends"),
        ("Object = A\n  just words\nEnd_Object\n", r"line 2: cannot read 'just words'"),
        ("Object = A\n  K = 1\n  K = 2\nEnd_Object\n", r"line 3: keyword K appears twice"),
        ('Object = A\n  K = "a"b\nEnd_Object\n', r"line 2: unterminated quoted string"),
    ],
)
def test_pvl_errors(text: str, message: str) -> None:
    with pytest.raises(LabelError, match=r"t.lbl: " + message):
        pvl.parse(text, "t.lbl")


TEXTS = st.one_of(
    st.sampled_from(
        [
            "",
            "NA",
            "-1",
            "0",
            "-5",
            "1e999",
            "nan",
            "9" * 40,
            "Line",
            "Sample",
            "2024-13-45T99:99:99Z",
            "ohrc",
            "<x>",
            "../a.img",
            "Raw",
        ]
    ),
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), max_size=24),
)


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_mutated_pds4_labels_raise_only_label_error(
    fixtures_dir: Path, tmp_path: Path, data: st.DataObject
) -> None:
    name = data.draw(st.sampled_from([MARCH, FEBRUARY]))
    tree = etree.parse(str(fixtures_dir / f"{name}.xml"))
    root = tree.getroot()
    for _ in range(data.draw(st.integers(0, 6))):
        element = data.draw(st.sampled_from([e for e in root.iter(tag=etree.Element)]))
        action = data.draw(st.sampled_from(["delete", "text", "unit"]))
        if action == "delete" and element is not root:
            element.getparent().remove(element)
        elif action == "text":
            element.text = data.draw(TEXTS)
        else:
            element.set("unit", data.draw(TEXTS))
    blob = etree.tostring(tree, xml_declaration=True, encoding="UTF-8")
    cut = data.draw(st.none() | st.integers(0, len(blob)))
    path = tmp_path / f"{name}.xml"
    path.write_bytes(blob if cut is None else blob[:cut])
    try:
        read_label(path)
    except LabelError:
        pass


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_mutated_isis_labels_raise_only_label_error(
    fixtures_dir: Path, tmp_path: Path, data: st.DataObject
) -> None:
    name = data.draw(st.sampled_from([ISIS_2025, ISIS_2020]))
    lines = (fixtures_dir / name).read_text().splitlines()
    for _ in range(data.draw(st.integers(0, 6))):
        if not lines:
            break
        index = data.draw(st.integers(0, len(lines) - 1))
        if data.draw(st.booleans()):
            del lines[index]
        else:
            lines[index] = lines[index].split("=")[0] + "= " + data.draw(TEXTS)
    text = "\n".join(lines)
    cut = data.draw(st.none() | st.integers(0, len(text)))
    path = tmp_path / name
    path.write_text(text if cut is None else text[:cut])
    try:
        read_label(path)
    except LabelError:
        pass
