"""Writing OHRC products (PDS4 label, raw IMG) and CSM ISDs, checked against the real
fixtures (read in place through ``fixtures_dir``, FIXTURES of conftest) and against
independent readers (NASA's pds4_tools, GDAL's PDS4 driver)."""

from __future__ import annotations

import dataclasses
import json
import warnings
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from lxml import etree

from pipeline.camera.isd import load_isd
from pipeline.camera.isd_writer import isd_to_json, write_isd
from pipeline.errors import ImageError
from pipeline.formats.image import OhrcImage
from pipeline.formats.label import Corner, ProductLabel
from pipeline.formats.pds4 import PDS4_NAMESPACES, read_label
from pipeline.formats.pds4_writer import utc_text, write_image, write_label

MARCH = "ch2_ohr_ncp_20240316T2008014680_d_img_d18"
FEBRUARY = "ch2_ohr_ncp_20240229T0921593215_d_img_d18"
ISD = "ch2_ohr_nrp_20251109T1108358871_d_img_d18_isd.json"
RAW_ID = "ch2_ohr_nrp_20251109t1108358871_d_img_d18"
CREATED = datetime(2025, 11, 20, 8, 30, 0, tzinfo=UTC)
PARAMS = "pds:Observation_Area/pds:Mission_Area/isda:Product_Parameters/isda:"
TABLES = ("body_rotation", "instrument_pointing", "instrument_position", "sun_position")
OPTIONAL_NONE = (
    "file_name",
    "file_size",
    "md5",
    "orbit_number",
    "roll_deg",
    "pitch_deg",
    "yaw_deg",
    "sun_azimuth_deg",
    "sun_elevation_deg",
    "solar_incidence_deg",
    "corners",
    "corners_source",
    "projection",
    "area",
    "job_id",
)
PATTERN = (np.arange(40 * 30).reshape(40, 30) * 7 % 256).astype(np.uint8)


@pytest.fixture
def march(fixtures_dir: Path) -> ProductLabel:
    """The record of the real March 2024 calibrated label."""
    return read_label(fixtures_dir / f"{MARCH}.xml")


def _written(label: ProductLabel, path: Path) -> ProductLabel:
    """Write ``label`` at ``path`` and read it back."""
    write_label(label, path, created=CREATED)
    return read_label(path)


def _same_record(written: ProductLabel, original: ProductLabel) -> None:
    """The records are equal but for where the label was read from."""
    assert dataclasses.replace(written, label_path=original.label_path) == original


def _tree_shape(path: Path) -> list[tuple[str, str | None]]:
    """Every element's namespace-qualified tag and unit attribute, in document order."""
    parser = etree.XMLParser(remove_comments=True, remove_pis=True)
    root = etree.parse(str(path), parser).getroot()
    return [(element.tag, element.get("unit")) for element in root.iter()]


def _product(tmp_path: Path, label: ProductLabel) -> Path:
    """Write the 40 x 30 test pattern and a label describing it; return the label path."""
    size, md5 = write_image(PATTERN, tmp_path / f"{label.product_id}.img")
    lines, samples = PATTERN.shape
    label = dataclasses.replace(
        label,
        lines=lines,
        samples=samples,
        file_size=size,
        md5=md5,
        file_name=f"{label.product_id}.img",
    )
    write_label(label, tmp_path / f"{label.product_id}.xml", created=CREATED)
    return tmp_path / f"{label.product_id}.xml"


# --- PDS4 label ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", [MARCH, FEBRUARY])
def test_real_label_round_trips(name: str, fixtures_dir: Path, tmp_path: Path) -> None:
    original = read_label(fixtures_dir / f"{name}.xml")
    _same_record(_written(original, tmp_path / f"{name}.xml"), original)


def test_line_time_is_written_with_the_2024_quirk(march: ProductLabel, tmp_path: Path) -> None:
    path = tmp_path / "label.xml"
    write_label(march, path, created=CREATED)
    element = (
        etree.parse(str(path))
        .getroot()
        .xpath(PARAMS + "line_exposure_duration", namespaces=PDS4_NAMESPACES)[0]
    )
    assert (element.text, element.get("unit")) == ("162.100", "ms")
    assert read_label(path).line_time_s == pytest.approx(162.1e-6)


def test_short_line_time_is_written_in_true_milliseconds(
    march: ProductLabel, tmp_path: Path
) -> None:
    label = dataclasses.replace(march, line_time_s=5e-6)
    assert _written(label, tmp_path / "label.xml").line_time_s == 5e-6


def test_missing_fields_are_left_out_and_listed(march: ProductLabel, tmp_path: Path) -> None:
    label = dataclasses.replace(
        march,
        product_id=RAW_ID,
        processing_level="raw",
        start_utc=datetime(2025, 11, 9, 11, 8, 35, 887100, tzinfo=UTC),
        stop_utc=datetime(2025, 11, 9, 11, 8, 51, 468900, tzinfo=UTC),
        altitude_m=90440.0,
        orbit_direction="descending",
        **dict.fromkeys(OPTIONAL_NONE),
        missing=OPTIONAL_NONE,
    )
    written = _written(label, tmp_path / "label.xml")
    _same_record(written, label)
    assert set(written.missing) == set(OPTIONAL_NONE)
    root = etree.parse(str(tmp_path / "label.xml")).getroot()
    assert not root.xpath(PARAMS + "roll | " + PARAMS + "job_id", namespaces=PDS4_NAMESPACES)


def test_system_footprint_round_trips(march: ProductLabel, tmp_path: Path) -> None:
    corners = (Corner(-85.0, 359.5), Corner(-85.1, 0.25), Corner(-85.9, 1.0), Corner(-85.8, 0.0))
    label = dataclasses.replace(march, corners=corners, corners_source="system")
    _same_record(_written(label, tmp_path / "label.xml"), label)


@pytest.mark.parametrize(
    "moment, text",
    [
        (datetime(2024, 3, 16, 20, 8, 1, 468000, tzinfo=UTC), "2024-03-16T20:08:01.4680Z"),
        (datetime(2024, 12, 31, 23, 59, 59, 999960, tzinfo=UTC), "2025-01-01T00:00:00.0000Z"),
    ],
)
def test_utc_text_has_four_decimals(moment: datetime, text: str) -> None:
    assert utc_text(moment) == text


@pytest.mark.parametrize("name", [MARCH, FEBRUARY])
def test_written_label_has_the_real_structure(
    name: str, fixtures_dir: Path, tmp_path: Path
) -> None:
    real = fixtures_dir / f"{name}.xml"
    path = tmp_path / "label.xml"
    write_label(read_label(real), path, created=CREATED)
    assert _tree_shape(path) == _tree_shape(real)
    real_root, root = (etree.parse(str(p)).getroot() for p in (real, path))
    assert root.nsmap == real_root.nsmap
    location = "{http://www.w3.org/2001/XMLSchema-instance}schemaLocation"
    assert root.get(location).split() == real_root.get(location).split()
    real_model, model = (r.getprevious() for r in (real_root, root))
    assert (model.target, model.get("href")) == (real_model.target, real_model.get("href"))


def test_pds4_tools_reads_the_product(march: ProductLabel, tmp_path: Path) -> None:
    pds4_tools = pytest.importorskip("pds4_tools")
    structures = pds4_tools.read(str(_product(tmp_path, march)), lazy_load=True, quiet=True)
    assert len(structures) == 1
    data = np.asarray(structures[0].data)
    assert (data.shape, data.dtype) == (PATTERN.shape, np.uint8)
    np.testing.assert_array_equal(data, PATTERN)


def test_gdal_reads_the_product(march: ProductLabel, tmp_path: Path) -> None:
    rasterio = pytest.importorskip("rasterio")
    with warnings.catch_warnings():  # OHRC labels have no map projection, as real ones
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        with rasterio.open(_product(tmp_path, march)) as dataset:
            assert (dataset.driver, dataset.count, dataset.dtypes) == ("PDS4", 1, ("uint8",))
            np.testing.assert_array_equal(dataset.read(1), PATTERN)


def test_own_image_reader_checks_the_product(march: ProductLabel, tmp_path: Path) -> None:
    label = read_label(_product(tmp_path, march))
    with OhrcImage.open(label, verify_md5=True) as image:
        np.testing.assert_array_equal(image.read_window(0, 0, 30, 40), PATTERN)


def test_write_image_rejects_other_arrays_and_leaves_no_file(tmp_path: Path) -> None:
    with pytest.raises(ImageError, match="uint8"):
        write_image(PATTERN.astype(np.uint16), tmp_path / "bad.img")
    write_image(PATTERN, tmp_path / "good.img")
    assert [p.name for p in tmp_path.iterdir()] == ["good.img"]


# --- ISD -------------------------------------------------------------------------------------


@pytest.fixture
def real_isd_path(fixtures_dir: Path) -> Path:
    """The real OHRC ISD written by ALE."""
    return fixtures_dir / ISD


def _assert_same(written: Any, original: Any, name: str) -> None:
    """Field-by-field equality of ISD records (numbers to a few ulp: km <-> m scaling)."""
    if dataclasses.is_dataclass(original):
        for field in dataclasses.fields(original):
            if field.name != "path":
                _assert_same(
                    getattr(written, field.name),
                    getattr(original, field.name),
                    f"{name}.{field.name}",
                )
    elif isinstance(original, (np.ndarray, float)):
        np.testing.assert_allclose(written, original, rtol=1e-15, atol=0, err_msg=name)
    else:
        assert written == original, name


def test_isd_round_trips(real_isd_path: Path, tmp_path: Path) -> None:
    original = load_isd(real_isd_path)
    write_isd(original, tmp_path / "isd.json")
    _assert_same(load_isd(tmp_path / "isd.json"), original, "isd")


def test_isd_has_the_real_layout(real_isd_path: Path, tmp_path: Path) -> None:
    real = json.loads(real_isd_path.read_text())
    write_isd(load_isd(real_isd_path), tmp_path / "isd.json")
    written = json.loads((tmp_path / "isd.json").read_text())
    assert list(written) == list(real)
    for table in TABLES:
        assert list(written[table]) == list(real[table]), table
    for key in ("name_platform", "name_sensor", "reference_height", "radii"):
        assert written[key] == real[key], key
    for table in TABLES:
        for key in real[table]:
            if key.endswith(("frames", "_original_size", "reference_frame")):
                assert written[table][key] == real[table][key], f"{table}.{key}"


def test_isd_naif_keywords_agree_with_the_kernels(real_isd_path: Path) -> None:
    real = json.loads(real_isd_path.read_text())["naif_keywords"]
    for key, value in isd_to_json(load_isd(real_isd_path))["naif_keywords"].items():
        if isinstance(value, str):
            assert value == real[key], key
        else:
            np.testing.assert_allclose(value, real[key], rtol=1e-9, atol=1e-12, err_msg=key)


def test_body_angular_velocities_match_ale(real_isd_path: Path) -> None:
    real = json.loads(real_isd_path.read_text())["body_rotation"]["angular_velocities"]
    computed = isd_to_json(load_isd(real_isd_path))["body_rotation"]["angular_velocities"]
    np.testing.assert_allclose(computed, real, rtol=1e-5)
