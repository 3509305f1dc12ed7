"""Ingestion into a real SQLite catalog: idempotence, updates, and bad files in a folder."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.catalog.ingest import IngestPathError, ingest_paths
from server.core.models import Camera, IngestionEvent, Product
from tests.conftest import ISD_FIXTURE, ISD_START, PDS4_FIXTURE, MakeProduct
from tests.server.conftest import WriteDtm, row_counts


def by_name(report) -> dict[str, object]:
    """Report lines by file name."""
    return {Path(line.path).name: line for line in report.lines}


def write_isd(label: Path, edit=None) -> Path:
    """Copy the real ISD next to ``label`` as ``<id>_isd.json``, optionally edited."""
    isd = json.loads(ISD_FIXTURE.read_text())
    if edit:
        edit(isd)
    path = label.with_name(f"{label.stem}_isd.json")
    path.write_text(json.dumps(isd))
    return path


@pytest.fixture
def good_folder(archive: Path, make_product: MakeProduct, write_dtm: WriteDtm) -> Path:
    """Two products with images (one with its real camera), one without image, one DTM."""
    folder = archive / "good"
    with_camera = make_product(folder, 100, 100, start=ISD_START, level="raw")
    write_isd(with_camera)
    make_product(folder, 20, 30)
    make_product(folder / "sub", 10, 12, with_image=False)
    write_dtm(folder / "nac_dtm.tif", nodata_rows=12)
    (folder / "notes.txt").write_text("ignored")
    return folder


def test_folder_is_catalogued_and_reingest_changes_nothing(
    session: Session, good_folder: Path, archive: Path
):
    first = ingest_paths(session, [good_folder], [archive])
    assert first.counts == {"added": 7}  # 3 labels, 2 images, 1 camera, 1 DTM
    assert first.errors == []
    counts = row_counts(session)
    assert counts["products"] == 3 and counts["reference_dtms"] == 1
    camera = session.scalars(select(Camera).where(Camera.source == "isd")).one()
    assert camera.status == "ok"
    assert camera.model_name == "USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL"
    without = session.scalars(select(Camera).where(Camera.source == "label")).all()
    assert len(without) == 2 and {c.isd_path for c in without} == {None}
    missing = [p for p in session.scalars(select(Product)) if p.image_status == "image missing"]
    assert len(missing) == 1

    snapshot = {p.id: (p.updated_at, p.label_sha256) for p in session.scalars(select(Product))}
    second = ingest_paths(session, [good_folder], [archive])
    assert {line.status for line in second.lines} == {"unchanged"}
    assert len(second.lines) == len(first.lines)
    session.expire_all()
    assert {
        p.id: (p.updated_at, p.label_sha256) for p in session.scalars(select(Product))
    } == snapshot
    after = row_counts(session)
    assert after.pop("ingestion_events") == 2 * counts.pop("ingestion_events")
    assert after == counts


def test_changed_label_is_updated(session: Session, archive: Path, make_product: MakeProduct):
    label = make_product(archive, 20, 30, sun_elevation=5.0)
    ingest_paths(session, [archive], [archive])
    label.write_text(label.read_text().replace(">5.000000<", ">7.500000<"))
    report = ingest_paths(session, [label], [archive])
    assert by_name(report)[label.name].status == "updated"
    session.expire_all()
    assert session.scalars(select(Product)).one().sun_elevation_deg == 7.5


def test_added_camera_updates_the_product(
    session: Session, archive: Path, make_product: MakeProduct
):
    label = make_product(archive, 100, 100, start=ISD_START, level="raw")
    ingest_paths(session, [archive], [archive])
    isd = write_isd(label)
    report = ingest_paths(session, [archive], [archive])
    assert by_name(report)[isd.name].status == "updated"
    assert session.scalars(select(Camera)).one().status == "ok"  # the label-only row, updated


def _nan_position(isd: dict) -> None:
    isd["instrument_position"]["positions"][0][0] = float("nan")


def _frame_model(isd: dict) -> None:
    isd["name_model"] = "USGS_ASTRO_FRAME_SENSOR_MODEL"


@pytest.mark.parametrize("edit, reason", [(_nan_position, "NaN"), (_frame_model, "name_model")])
def test_bad_camera_is_an_error_but_the_product_is_catalogued(
    session: Session, archive: Path, make_product: MakeProduct, edit, reason: str
):
    label = make_product(archive, 100, 100, start=ISD_START, level="raw")
    isd = write_isd(label, edit)
    report = by_name(ingest_paths(session, [archive], [archive]))
    assert report[label.name].status == "added"
    assert report[isd.name].status == "error" and reason in report[isd.name].message
    camera = session.scalars(select(Camera)).one()
    assert camera.status.startswith("invalid: ") and reason in camera.status


def test_an_isd_nested_200000_deep_is_a_camera_error_for_that_file_only(
    session: Session, archive: Path, make_product: MakeProduct
):
    """Python's JSON parser overflows its stack on it (RecursionError): it is an invalid
    camera of its product, and the folder's other products are catalogued after it."""
    deep = make_product(archive, 100, 100, start=ISD_START, level="raw")
    isd = deep.with_name(f"{deep.stem}_isd.json")
    isd.write_text("[" * 200_000 + "]" * 200_000)
    later = make_product(archive / "z-later", 20, 30)
    report = by_name(ingest_paths(session, [archive], [archive]))
    assert report[deep.name].status == "added" and report[later.name].status == "added"
    assert report[isd.name].status == "error" and "nested" in report[isd.name].message
    camera = session.get(Product, deep.stem).camera
    assert camera.status.startswith("invalid: ") and "200000 levels deep" in camera.status


def test_camera_of_another_image_is_invalid(
    session: Session, archive: Path, make_product: MakeProduct
):
    label = make_product(archive, 100, 100, level="raw")  # another start time
    isd = write_isd(label)
    line = by_name(ingest_paths(session, [archive], [archive]))[isd.name]
    assert line.status == "error" and "another image" in line.message


def test_bad_files_are_reported_and_change_nothing_else(
    session: Session,
    archive: Path,
    good_folder: Path,
    make_product: MakeProduct,
    write_dtm: WriteDtm,
):
    ingest_paths(session, [good_folder], [archive])
    before = {
        p.id: (p.updated_at, p.label_sha256, p.image_status)
        for p in session.scalars(select(Product))
    }

    mixed = archive / "mixed"
    good = make_product(mixed, 8, 9)
    (mixed / "broken.xml").write_text("<Product_Observational><unclosed>")
    other = PDS4_FIXTURE.read_text().replace(
        "orbiter high resolution camera", "imaging infrared spectrometer"
    )
    (mixed / "iirs.xml").write_text(other.replace("ch2_ohr_", "ch2_iir_"))
    truncated = make_product(mixed, 40, 50)
    image = truncated.with_suffix(".img")
    image.write_bytes(image.read_bytes()[:1000])
    write_dtm(mixed / "no_crs.tif", crs=None)
    report = by_name(ingest_paths(session, [mixed], [archive]))

    assert report[good.name].status == "added"
    assert "malformed XML" in report["broken.xml"].message
    assert "not an OHRC label" in report["iirs.xml"].message
    assert "truncated" in report[image.name].message
    assert report[truncated.name].status == "error"
    assert "has no CRS" in report["no_crs.tif"].message
    errors = {name for name, line in report.items() if line.status == "error"}
    assert errors == {"broken.xml", "iirs.xml", image.name, truncated.name, "no_crs.tif"}

    session.expire_all()
    products = {p.id: p for p in session.scalars(select(Product))}
    assert set(products) == set(before) | {good.stem}
    assert {
        pid: (p.updated_at, p.label_sha256, p.image_status)
        for pid, p in products.items()
        if pid in before
    } == before
    assert row_counts(session)["reference_dtms"] == 1
    events = session.scalars(select(IngestionEvent).where(IngestionEvent.status == "error"))
    assert {Path(e.path).name for e in events} == errors


def test_truncated_image_of_a_catalogued_product_keeps_the_old_record(
    session: Session, archive: Path, make_product: MakeProduct
):
    label = make_product(archive, 20, 30)
    ingest_paths(session, [archive], [archive])
    image = label.with_suffix(".img")
    image.write_bytes(image.read_bytes()[:100])
    report = by_name(ingest_paths(session, [archive], [archive]))
    assert report[label.name].status == "error"
    session.expire_all()
    assert session.scalars(select(Product)).one().image_size == 20 * 30


def test_isis_label_is_skipped(session: Session, fixtures_dir: Path, archive: Path):
    isis = shutil.copy(fixtures_dir / "ch2_ohr_nrp_20251109T1108358871_d_img_d18_isis.lbl", archive)
    line = ingest_paths(session, [isis], [archive]).lines[0]
    assert (line.status, line.message) == ("skipped", "ISIS cube label; ingest the PDS4 product")
    assert row_counts(session)["products"] == 0


def test_paths_outside_the_roots_or_missing_are_refused(
    session: Session, tmp_path: Path, archive: Path
):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    messages = []
    for given in (outside, archive / "absent", outside / "absent"):
        with pytest.raises(
            IngestPathError, match="no such file or folder, or it is outside the archive roots"
        ) as refused:
            ingest_paths(session, [given], [archive])
        messages.append(str(refused.value).replace(str(given), "<path>"))
    assert len(set(messages)) == 1  # no existence oracle


def test_symlink_out_of_the_roots_is_not_followed(
    session: Session, tmp_path: Path, archive: Path, make_product: MakeProduct
):
    label = make_product(tmp_path / "private", 5, 6)
    (archive / label.name).symlink_to(label)
    line = ingest_paths(session, [archive], [archive]).lines[0]
    assert line.status == "skipped" and "outside the archive roots" in line.message
    assert row_counts(session)["products"] == 0
