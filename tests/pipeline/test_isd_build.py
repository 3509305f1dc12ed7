"""Cameras from SPICE kernels without ISIS, against ALE's own ISD of the fixture product.

The fixture ISD (tests/fixtures/ohrc) was written by ALE from the mission's kernels; the
kernels folder holds excerpts of the same SPK and CK files. The ISD built here must equal
ALE's to machine precision, and a PDS4 label of the same image must give the same camera.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from pipeline.camera.isd import parse_isd
from pipeline.camera.isd_build import camera_path, isd_from_kernels
from pipeline.camera.spice_kernels import KernelSet, index_file
from pipeline.errors import CameraError
from pipeline.formats.pds4 import PDS4_NAMESPACES, read_label
from server.cli import main
from tests.conftest import FIXTURES, ISD_FIXTURE, PDS4_FIXTURE

ISIS_LABEL = FIXTURES / "ch2_ohr_nrp_20251109T1108358871_d_img_d18_isis.lbl"
KERNELS = FIXTURES / "kernels"


@pytest.fixture(scope="module")
def ale() -> dict:
    return json.loads(ISD_FIXTURE.read_text())


@pytest.fixture(scope="module")
def built() -> dict:
    return isd_from_kernels(read_label(ISIS_LABEL), KernelSet.open(KERNELS)).isd


def _angle_deg(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation angle between two sets of unit quaternions [w, x, y, z], degrees."""
    dots = np.clip(np.abs(np.sum(q1 * q2, axis=1)), 0.0, 1.0)
    return np.degrees(2.0 * np.arccos(dots))


def test_layout_and_constants_equal_ales(ale, built):
    assert list(built) == list(ale)
    assert list(built["naif_keywords"]) == list(ale["naif_keywords"])
    assert built["naif_keywords"] == ale["naif_keywords"]
    for key in (
        "image_lines",
        "image_samples",
        "name_sensor",
        "name_model",
        "radii",
        "detector_center",
        "focal_length_model",
        "focal2pixel_lines",
        "focal2pixel_samples",
        "optical_distortion",
        "starting_ephemeris_time",
        "center_ephemeris_time",
        "line_scan_rate",
    ):
        assert built[key] == ale[key], key
    for table in ("instrument_position", "instrument_pointing", "body_rotation", "sun_position"):
        assert built[table]["ephemeris_times"] == pytest.approx(
            ale[table]["ephemeris_times"], abs=1e-6
        )
        assert len(built[table]["ephemeris_times"]) == len(ale[table]["ephemeris_times"])
    assert np.allclose(
        built["instrument_pointing"]["constant_rotation"],
        ale["instrument_pointing"]["constant_rotation"],
        atol=1e-15,
    )


def test_states_equal_ales_to_machine_precision(ale, built):
    for table in ("instrument_position", "sun_position"):
        mine, theirs = built[table], ale[table]
        gap_km = np.abs(np.subtract(mine["positions"], theirs["positions"])).max()
        assert gap_km * 1e6 < 1.0, f"{table}: {gap_km * 1e6:.3g} mm"
        assert np.abs(np.subtract(mine["velocities"], theirs["velocities"])).max() < 1e-9


def test_rotations_equal_ales(ale, built):
    pointing = [np.array(t["instrument_pointing"]["quaternions"]) for t in (built, ale)]
    assert _angle_deg(*pointing).max() < 1e-8
    body = [np.array(t["body_rotation"]["quaternions"]) for t in (built, ale)]
    assert np.abs(body[0] - body[1]).max() < 1e-12
    rates = [np.array(t["body_rotation"]["angular_velocities"]) for t in (built, ale)]
    assert np.abs(rates[0] - rates[1]).max() < 1e-18


def test_built_camera_matches_ales_on_the_ground(ale, built):
    """The whole strip's geometry (full-size detector) agrees within a millimetre."""
    import dataclasses

    from pipeline.camera import LinescanCamera

    cameras = [
        LinescanCamera(dataclasses.replace(parse_isd(d), image_lines=101051, image_samples=12000))
        for d in (built, ale)
    ]
    rng = np.random.default_rng(3)
    lines, samples = rng.uniform(0, 101051, 500), rng.uniform(0, 12000, 500)
    ground = [c.image_to_ground(lines, samples) for c in cameras]
    assert np.linalg.norm(ground[0] - ground[1], axis=1).max() < 1e-3


def _pds4_label_of_the_fixture_product(folder: Path) -> Path:
    """A PDS4 label (the real PDS4 fixture edited) describing the ISIS label's image."""
    root = etree.parse(str(PDS4_FIXTURE)).getroot()
    values = {
        "//pds:start_date_time": "2025-11-09T11:08:35.8871Z",
        "//pds:stop_date_time": "2025-11-09T11:08:51.4689Z",
        "//pds:Axis_Array[pds:axis_name='Line']/pds:elements": "100",
        "//pds:Axis_Array[pds:axis_name='Sample']/pds:elements": "100",
        "//isda:line_exposure_duration": "0.1621",
        "//pds:logical_identifier": (
            "urn:isro:isda:ch2_cho.ohr:data_raw:ch2_ohr_nrp_20251109t1108358871_d_img_d18"
        ),
        "//pds:File/pds:file_name": "ch2_ohr_nrp_20251109T1108358871_d_img_d18.img",
    }
    for xpath, text in values.items():
        found = root.xpath(xpath, namespaces=PDS4_NAMESPACES)
        assert found, xpath
        for element in found:
            element.text = text
    path = folder / "ch2_ohr_nrp_20251109T1108358871_d_img_d18.xml"
    etree.ElementTree(root).write(str(path), xml_declaration=True, encoding="UTF-8")
    return path


def test_a_pds4_label_of_the_same_image_gives_the_same_camera(tmp_path, built):
    label = read_label(_pds4_label_of_the_fixture_product(tmp_path))
    assert label.label_format == "pds4"
    assert label.line_time_s == pytest.approx(1.621e-4)
    other = isd_from_kernels(label, KernelSet.open(KERNELS)).isd
    for key in (
        "starting_ephemeris_time",
        "center_ephemeris_time",
        "line_scan_rate",
        "image_lines",
        "image_samples",
        "naif_keywords",
    ):
        assert other[key] == built[key], key
    for table, field in (
        ("instrument_position", "positions"),
        ("instrument_pointing", "quaternions"),
    ):
        assert np.array_equal(other[table][field], built[table][field])


def test_line_time_from_the_span_is_offered(built):
    label = read_label(ISIS_LABEL)
    camera = isd_from_kernels(label, KernelSet.open(KERNELS), line_time="span")
    report = camera.report
    assert report["label_line_time_s"] == pytest.approx(162.1e-6)
    # (stop - start) / lines of the whole image (AlphaCube: 101051 lines): 154.2 us.
    assert report["span_line_time_s"] == pytest.approx(15.5818 / 101051, rel=1e-9)
    assert report["line_time_source"] == "span"
    assert camera.isd["line_scan_rate"][0][2] == pytest.approx(154.197e-6, abs=1e-9)
    with pytest.raises(CameraError, match="choose one of label, span"):
        isd_from_kernels(label, KernelSet.open(KERNELS), line_time="mean")


def test_a_product_no_kernel_covers_is_refused_with_what_is_missing():
    label = read_label(PDS4_FIXTURE)  # 2024-03-16, outside the kernels' two spans
    with pytest.raises(
        CameraError,
        match=r"no position kernel .* covers "
        r"2024-03-16T20:08:01 - 20:08:17 for CHANDRAYAAN-2 "
        r"\(-152\)",
    ):
        isd_from_kernels(label, KernelSet.open(KERNELS))


def test_missing_attitude_is_named(tmp_path):
    for path in KERNELS.iterdir():
        if path.suffix != ".bc":
            shutil.copy(path, tmp_path)
    with pytest.raises(
        CameraError,
        match=r"no attitude kernel .* covers 2025-11-09T11:08:35 - "
        r"11:08:51 for CH2_ORBITER \(-152001\)",
    ):
        isd_from_kernels(read_label(ISIS_LABEL), KernelSet.open(tmp_path))


def test_only_the_kernels_an_image_needs_are_loaded():
    """The CK and SPK excerpts of the image time and the one light time before it (the
    Sun's state for LT+S) are selected; a span far from both selects neither."""
    kernels = KernelSet.open(KERNELS)
    label = read_label(ISIS_LABEL)
    camera = isd_from_kernels(label, kernels)
    names = sorted(Path(p).name for p in camera.report["kernels"])
    assert names == sorted(p.name for p in KERNELS.glob("*_[01].b*"))
    start = camera.isd["starting_ephemeris_time"]
    first = [k for k in kernels.kernels if k.kind == "ck" and k.path.name.endswith("_0.bc")][0]
    assert not first.touches(start + 3600, start + 3700)


def test_isis_data_area_layout_and_meta_kernel(tmp_path, built):
    area = tmp_path / "chandrayaan2" / "kernels"
    kinds = {".bsp": "spk", ".bc": "ck", ".tls": "lsk", ".tpc": "pck", ".tsc": "sclk"}
    for path in KERNELS.iterdir():
        (area / kinds[path.suffix]).mkdir(parents=True, exist_ok=True)
        shutil.copy(path, area / kinds[path.suffix] / path.name)
    from_area = isd_from_kernels(read_label(ISIS_LABEL), KernelSet.open(tmp_path)).isd
    assert from_area["instrument_position"] == built["instrument_position"]

    names = "\n".join(f"'$AREA/{p.parent.name}/{p.name}'" for p in sorted(area.rglob("*.*")))
    meta = tmp_path / "ch2.tm"
    meta.write_text(
        f"\\begindata\nPATH_VALUES = ( {_continued(str(area))} )\n"
        "PATH_SYMBOLS = ( 'AREA' )\n"
        f"KERNELS_TO_LOAD = ( {names} )\n\\begintext\n"
    )
    kernels = KernelSet.open(meta)
    assert kernels.counts() == {"ck": 2, "spk": 2, "lsk": 1, "pck": 1, "sclk": 1}
    from_meta = isd_from_kernels(read_label(ISIS_LABEL), kernels).isd
    assert from_meta["instrument_pointing"] == built["instrument_pointing"]


def _continued(text: str, width: int = 40) -> str:
    """A string value of a text kernel, split into pieces joined by SPICE's '+' continuation
    (kernel strings hold at most 80 characters a line)."""
    pieces = [text[i : i + width] for i in range(0, len(text), width)]
    return "\n".join(f"'{piece}+'" for piece in pieces[:-1]) + f"\n'{pieces[-1]}'"


def test_coverage_index_is_kept_and_refreshed(tmp_path):
    folder = tmp_path / "k"
    shutil.copytree(KERNELS, folder)
    index = index_file(tmp_path / "data", folder)
    first = KernelSet.open(folder, index)
    saved = json.loads(index.read_text())
    assert len(saved["kernels"]) == 7
    spk = next(k for k in first.kernels if k.path.name.endswith("_1.bsp"))
    assert {c.object_id for c in spk.coverage} == {-152, 3, 10, 301}
    # A kept entry is trusted while the file's stamp is unchanged: an edited entry shows.
    for entry in saved["kernels"]:
        if entry["stamp"].startswith(str(spk.path)):
            entry["coverage"] = [[-152, 0.0, 1.0]]
    index.write_text(json.dumps(saved))
    assert not next(k for k in KernelSet.open(folder, index).kernels if k.path == spk.path).covers(
        -152, 815958590.0, 815958591.0
    )
    # A touched file is read again.
    os.utime(spk.path, ns=(1, 1))
    again = next(k for k in KernelSet.open(folder, index).kernels if k.path == spk.path)
    assert again.covers(-152, 815958590.0, 815958591.0)


def test_a_folder_without_kernels_is_refused(tmp_path):
    with pytest.raises(CameraError, match="no SPICE kernel found"):
        KernelSet.open(tmp_path)
    with pytest.raises(CameraError, match="kernels folder not found"):
        KernelSet.open(tmp_path / "absent")


def test_ohrc_camera_writes_isds_and_reports_failures(tmp_path, capsys, ale):
    label = tmp_path / ISIS_LABEL.name
    shutil.copy(ISIS_LABEL, label)
    data = ["--data-dir", str(tmp_path / "data")]
    assert main(["camera", str(label), "--kernels", str(KERNELS), "--json", *data]) == 0
    rows = json.loads(capsys.readouterr().out)
    written = camera_path(read_label(label))
    assert rows[0]["source"] == "spice" and rows[0]["isd"] == str(written)
    mine = json.loads(written.read_text())
    assert np.allclose(
        mine["instrument_position"]["positions"],
        ale["instrument_position"]["positions"],
        rtol=0,
        atol=1e-6,
    )

    out = tmp_path / "out"
    status = main(
        [
            "camera",
            str(label),
            str(PDS4_FIXTURE),
            "--kernels",
            str(KERNELS),
            "--out",
            str(out),
            *data,
        ]
    )
    captured = capsys.readouterr()
    assert status == 1
    assert "ok     spice" in captured.out and "no position kernel" in captured.out
    assert "1 of 2 products got no camera" in captured.err
    assert [p.name for p in out.iterdir()] == [written.name]
    assert not list(out.glob(".*"))  # no partial file left
