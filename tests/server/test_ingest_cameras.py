"""Cameras built at ingest (server.catalog.product_camera), on a real SQLite catalog and the real
SPICE kernels of ch2_ohr_nrp_20251109T1108358871: a PDS4 label of that product gets a
``spice`` camera written into the data directory, a product no kernel covers is catalogued
with ``label`` geometry and the advice, re-ingesting changes nothing, and a product that
had none gets one when kernels come."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session

from pipeline.camera import LinescanCamera, load_isd
from server.catalog.ingest import ingest_paths
from server.catalog.product_camera import CameraBuilder
from server.core.models import Camera, Product
from server.core.settings import Settings
from tests.conftest import ISD_FIXTURE, ISD_START, ISD_STOP, KERNELS, LINE_TIME_S, MakeProduct
from tests.server.test_ingest import by_name


@pytest.fixture
def covered(archive: Path, make_product: MakeProduct) -> Path:
    """A PDS4 label (and image) of the product the fixture kernels cover."""
    return make_product(archive / "covered", 100, 100, start=ISD_START, stop=ISD_STOP, level="raw")


def builder(settings: Settings, kernels: Path | None = KERNELS) -> CameraBuilder:
    return CameraBuilder.open(settings.data_dir, kernels)


def test_a_product_without_isd_gets_its_camera_from_the_kernels(
    session: Session, settings: Settings, archive: Path, covered: Path
):
    report = ingest_paths(session, [archive], [archive], cameras=builder(settings))
    assert report.errors == []
    camera = session.scalars(select(Camera)).one()
    assert (camera.source, camera.status) == ("spice", "ok")
    isd_path = settings.data_dir / "cameras" / f"{covered.stem}_isd.json"
    assert camera.isd_path == str(isd_path) and isd_path.is_file()
    assert not list(covered.parent.glob("*.json"))  # nothing written into the archive
    lines = by_name(report)
    assert lines[isd_path.name].kind == "camera" and lines[isd_path.name].status == "added"
    assert lines[isd_path.name].message.startswith("built from SPICE kernels")
    assert lines[covered.name].message == ""

    built = camera.report
    assert built["line_time_source"] == "label"
    assert built["line_time_s"] == pytest.approx(LINE_TIME_S)
    assert built["span_line_time_s"] == pytest.approx(15.5818 / 100, rel=1e-4)
    assert sorted(Path(k).suffix for k in built["kernels"]) == [".bc", ".bc", ".bsp", ".bsp"]
    assert built["inputs"] == {"kernels": str(KERNELS.resolve()), "oat": None}

    # the same camera as ALE's ISD of this image, to the millimetre
    ours, ale = (LinescanCamera(load_isd(p)) for p in (isd_path, ISD_FIXTURE))
    line, sample = np.meshgrid([0.5, 50.0, 99.5], [0.5, 50.0, 99.5])
    offsets = np.linalg.norm(
        ours.image_to_ground(line.ravel(), sample.ravel())
        - ale.image_to_ground(line.ravel(), sample.ravel()),
        axis=1,
    )
    assert offsets.max() < 1e-3


def test_reingest_leaves_the_built_camera_alone(
    session: Session, settings: Settings, archive: Path, covered: Path
):
    ingest_paths(session, [archive], [archive], cameras=builder(settings))
    camera = session.scalars(select(Camera)).one()
    before = (camera.sha256, Path(camera.isd_path).stat().st_mtime_ns)
    for kernels in (KERNELS, None):  # the same kernels, or none: a spice camera is kept
        again = ingest_paths(session, [archive], [archive], cameras=builder(settings, kernels))
        assert {line.status for line in again.lines} == {"unchanged"}
    session.expire_all()
    camera = session.scalars(select(Camera)).one()
    assert (camera.sha256, Path(camera.isd_path).stat().st_mtime_ns) == before


def test_a_product_no_kernel_covers_has_label_geometry_and_the_advice(
    session: Session, settings: Settings, archive: Path, make_product: MakeProduct
):
    label = make_product(archive, 20, 30)  # 2024: outside the kernels
    report = ingest_paths(session, [archive], [archive], cameras=builder(settings))
    assert report.errors == [] and report.counts == {"added": 2}  # label, image
    camera = session.scalars(select(Camera)).one()
    assert camera.source == "label" and camera.isd_path is None
    assert camera.status.startswith("no camera file beside the label; ")
    assert "no position kernel in" in camera.status and "no .oat file found" in camera.status
    assert camera.report == {"inputs": {"kernels": str(KERNELS.resolve()), "oat": None}}
    message = by_name(report)[label.name].message
    for advice in (
        "no position kernel",
        f"ohrc camera {label} --kernels DIR",
        "ohrc ingest PATH --kernels DIR",
        ".oat orbit and attitude file",
    ):
        assert advice in message
    assert not (settings.data_dir / "cameras").exists()

    again = ingest_paths(session, [archive], [archive], cameras=builder(settings))
    assert {line.status for line in again.lines} == {"unchanged"}
    assert by_name(again)[label.name].message == message


def test_a_product_without_camera_gets_one_when_kernels_come(
    session: Session, settings: Settings, archive: Path, covered: Path
):
    first = ingest_paths(session, [archive], [archive], cameras=builder(settings, None))
    assert session.scalars(select(Camera)).one().source == "label"
    assert "no .oat file found" in by_name(first)[covered.name].message
    second = ingest_paths(session, [archive], [archive], cameras=builder(settings))
    assert by_name(second)[covered.name].status == "updated"
    session.expire_all()
    product = session.scalars(select(Product)).one()
    assert (product.camera.source, product.camera.status) == ("spice", "ok")


def test_without_a_builder_a_product_has_label_geometry(
    session: Session, archive: Path, covered: Path
):
    report = ingest_paths(session, [archive], [archive])
    camera = session.scalars(select(Camera)).one()
    assert (camera.source, camera.status) == ("label", "no camera file beside the label")
    assert "ohrc ingest PATH --kernels DIR" in by_name(report)[covered.name].message
