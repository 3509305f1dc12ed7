"""A download as it comes (server.catalog.unpack, pipeline.formats.download): a zip laid out
as PRADAN's (``data/``, ``geometry/``, ``miscellaneous/``, ``browse/``) is unpacked into the
archive root and ingested with its ancillary files and the geolocation check of its camera; a zip
with a bad MD5 or an entry that escapes is refused with nothing left behind."""

from __future__ import annotations

import hashlib
import stat
import zipfile
from pathlib import Path

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session

from pipeline.camera import LinescanCamera, load_isd
from pipeline.camera.oat_format import write_oat
from pipeline.geometry.geodesy import xyz_to_lonlat
from server.catalog.ingest import ingest_paths
from server.catalog.product_camera import CameraBuilder
from server.catalog.unpack import MARKER
from server.core.models import Product
from server.core.settings import Settings
from tests.conftest import ISD_FIXTURE, ISD_START, ISD_STOP, KERNELS, MakeProduct, write_lattice
from tests.oat_support import records_of, truth_records
from tests.server.conftest import row_counts
from tests.server.test_ingest import by_name

DAY = "20251109"
PRODUCT = "ch2_ohr_nrp_20251109T1108358871"
"""The product the fixture kernels cover (its real ISD draws the lattice)."""


@pytest.fixture
def downloads(tmp_path: Path) -> Path:
    folder = tmp_path / "downloads"
    folder.mkdir()
    return folder


def make_download(folder: Path, make_product: MakeProduct, north_m: float = 0.0) -> Path:
    """A download's tree of the covered product under ``folder``: label and image, the
    lattice drawn from the real ISD (moved ``north_m`` metres) with its label, an orbit
    and attitude file and header, a browse image with its label."""
    camera = LinescanCamera(load_isd(ISD_FIXTURE))
    lon, lat, _ = xyz_to_lonlat(camera.footprint())
    label = make_product(
        folder / "data" / "raw" / DAY,
        100,
        100,
        start=ISD_START,
        stop=ISD_STOP,
        level="raw",
        corners=list(zip(lat, lon)),
    )
    geometry = folder / "geometry" / "raw" / DAY
    write_lattice(geometry / f"{PRODUCT}_g_grd_d18.csv", camera, north_m=north_m)
    (geometry / f"{PRODUCT}_g_grd_d18.xml").write_text("<Product_Observational/>")
    misc = folder / "miscellaneous" / "raw" / DAY
    misc.mkdir(parents=True)
    write_oat(misc / f"{PRODUCT}_d_oat_d18.oat", records_of(truth_records(ISD_START, ISD_STOP)))
    browse = folder / "browse" / "raw" / DAY
    browse.mkdir(parents=True)
    (browse / f"{PRODUCT}_b_brw_d18.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    (browse / f"{PRODUCT}_b_brw_d18.xml").write_text("<Product_Browse/>")
    return label


def zip_tree(tree: Path, zip_path: Path, extra: dict[str, bytes] | None = None) -> Path:
    """Zip every file under ``tree`` by its relative path, plus ``extra`` entries."""
    with zipfile.ZipFile(zip_path, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(p for p in tree.rglob("*") if p.is_file()):
            archive.write(path, path.relative_to(tree).as_posix())
        for name, data in (extra or {}).items():
            archive.writestr(name, data)
    return zip_path


def ingest_zip(
    session: Session,
    settings: Settings,
    archive: Path,
    zip_path: Path,
    kernels: Path | None = KERNELS,
):
    return ingest_paths(
        session,
        [zip_path],
        [archive, zip_path.parent],
        cameras=CameraBuilder.open(settings.data_dir, kernels),
        unpack_root=archive,
        progress=lambda line: None,
    )


def test_a_download_zip_is_unpacked_and_ingested_with_its_ancillary_files(
    session: Session,
    settings: Settings,
    archive: Path,
    downloads: Path,
    tmp_path: Path,
    make_product: MakeProduct,
):
    make_download(tmp_path / "tree", make_product)
    zip_path = zip_tree(tmp_path / "tree", downloads / f"{PRODUCT}_d_img_d18.zip")
    progress: list[str] = []
    report = ingest_paths(
        session,
        [zip_path],
        [archive, downloads],
        cameras=CameraBuilder.open(settings.data_dir, KERNELS),
        unpack_root=archive,
        progress=progress.append,
    )
    assert report.errors == []
    unpacked = archive / zip_path.stem
    assert sorted(p.name for p in archive.iterdir()) == [unpacked.name]  # no temporary left
    assert (unpacked / MARKER).is_file()
    assert any("MD5" in line and "ok" in line for line in progress)
    assert sum(line.endswith(" bytes)") for line in progress) == 8  # one line per file

    product = session.scalars(select(Product)).one()
    assert product.label_path == str(unpacked / "data" / "raw" / DAY / f"{product.id}.xml")
    ancillary = {kind: Path(path) for kind, path in product.ancillary.items()}
    assert ancillary == {
        "oat": unpacked / "miscellaneous" / "raw" / DAY / f"{PRODUCT}_d_oat_d18.oat",
        "oath": unpacked / "miscellaneous" / "raw" / DAY / f"{PRODUCT}_d_oat_d18.oath",
        "grid": unpacked / "geometry" / "raw" / DAY / f"{PRODUCT}_g_grd_d18.csv",
        "browse": unpacked / "browse" / "raw" / DAY / f"{PRODUCT}_b_brw_d18.png",
    }
    camera = product.camera
    assert (camera.source, camera.status) == ("spice", "ok")
    assert camera.geolocation_points == 121 and camera.geolocation_max_m < 0.01
    line = by_name(report)[Path(camera.isd_path).name]
    assert (
        "geolocation against the lattice: median 0.0 m, max 0.0 m over 121 points" in line.message
    )
    assert {Path(line.path).suffix for line in report.lines} == {".xml", ".img", ".json"}

    again = ingest_zip(session, settings, archive, zip_path)
    assert {line.status for line in again.lines} == {"unchanged"}


def test_the_geolocation_check_measures_a_moved_lattice(
    session: Session, settings: Settings, archive: Path, make_product: MakeProduct
):
    make_download(archive / "download", make_product, north_m=40.0)
    ingest_paths(
        session, [archive], [archive], cameras=CameraBuilder.open(settings.data_dir, KERNELS)
    )
    camera = session.scalars(select(Product)).one().camera
    assert camera.geolocation_median_m == pytest.approx(40.0, abs=0.05)
    assert camera.geolocation_max_m == pytest.approx(40.0, abs=0.05)


def test_an_unreadable_lattice_is_reported_and_the_camera_kept(
    session: Session, settings: Settings, archive: Path, make_product: MakeProduct
):
    make_download(archive / "download", make_product)
    lattice = next((archive / "download" / "geometry").rglob("*.csv"))
    lattice.write_text("no header\n")
    report = ingest_paths(
        session, [archive], [archive], cameras=CameraBuilder.open(settings.data_dir, KERNELS)
    )
    camera = session.scalars(select(Product)).one().camera
    assert camera.status == "ok" and camera.geolocation_points is None
    assert "names no longitude/lon column" in camera.report["geolocation_error"]
    assert "geolocation not checked" in by_name(report)[Path(camera.isd_path).name].message


def test_without_kernels_the_downloads_oat_file_is_tried(
    session: Session, settings: Settings, archive: Path, make_product: MakeProduct
):
    make_download(archive / "download", make_product)
    ingest_paths(session, [archive], [archive], cameras=CameraBuilder.open(settings.data_dir, None))
    product = session.scalars(select(Product)).one()
    oat = product.ancillary["oat"]
    assert product.camera.report["inputs"]["oat"][0] == oat
    assert (product.camera.source, product.camera.status) == ("oat", "ok")
    assert product.camera.report["quaternion_convention"] == "scalar first, J2000 to frame"
    # the camera from the OAT file agrees with the lattice drawn from ALE's ISD
    assert product.camera.geolocation_max_m < 1.0


def test_a_damaged_oat_file_leaves_label_geometry_and_says_why(
    session: Session, settings: Settings, archive: Path, make_product: MakeProduct
):
    make_download(archive / "download", make_product)
    oat = next((archive / "download" / "miscellaneous").rglob("*.oat"))
    oat.write_text("ORBTATTD\n")
    ingest_paths(session, [archive], [archive], cameras=CameraBuilder.open(settings.data_dir, None))
    product = session.scalars(select(Product)).one()
    assert product.camera.source == "label" and oat.name in product.camera.status


def _bad_md5(tree: Path) -> None:
    label = next((tree / "data").rglob("*.xml"))
    text = label.read_text()
    md5 = hashlib.md5(next((tree / "data").rglob("*.img")).read_bytes()).hexdigest()
    label.write_text(text.replace(md5, "0" * 32))


def _symlink(archive: zipfile.ZipFile) -> None:
    entry = zipfile.ZipInfo("data/raw/link.xml")
    entry.external_attr = (stat.S_IFLNK | 0o777) << 16
    archive.writestr(entry, "/etc/passwd")


@pytest.mark.parametrize(
    ("spoil", "words"),
    [
        ("md5", "differs from the label's"),
        ("../escape.txt", "may not contain '..'"),
        ("/tmp/absolute.txt", "must be relative"),
        ("data\\..\\escape.txt", "must be relative"),
        ("symlink", "is a symbolic link"),
        ("twice", "is given twice"),
    ],
)
def test_a_bad_or_unsafe_zip_is_refused_with_nothing_left_behind(
    session: Session,
    settings: Settings,
    archive: Path,
    downloads: Path,
    tmp_path: Path,
    make_product: MakeProduct,
    spoil: str,
    words: str,
):
    tree = tmp_path / "tree"
    make_download(tree, make_product)
    if spoil == "md5":
        _bad_md5(tree)
    zip_path = zip_tree(
        tree, downloads / "download.zip", {spoil: b"x"} if spoil.endswith(".txt") else None
    )
    if spoil in ("symlink", "twice"):
        with zipfile.ZipFile(zip_path, "a") as appended:
            if spoil == "symlink":
                _symlink(appended)
            else:
                with pytest.warns(UserWarning, match="Duplicate name"):
                    appended.writestr(f"data/raw/{DAY}/{PRODUCT}_d_img_d18.img", b"x")
    before = row_counts(session)
    report = ingest_zip(session, settings, archive, zip_path)
    assert [(line.kind, line.status) for line in report.lines] == [("archive", "error")]
    assert words in report.lines[0].message and str(zip_path) in report.lines[0].message
    assert list(archive.iterdir()) == []
    assert not (tmp_path / "escape.txt").exists() and not Path("/tmp/absolute.txt").exists()
    after = row_counts(session)
    assert after.pop("ingestion_events") == before.pop("ingestion_events") + 1
    assert after == before


def test_a_folder_of_that_name_not_unpacked_here_is_not_replaced(
    session: Session,
    settings: Settings,
    archive: Path,
    downloads: Path,
    tmp_path: Path,
    make_product: MakeProduct,
):
    make_download(tmp_path / "tree", make_product)
    zip_path = zip_tree(tmp_path / "tree", downloads / "download.zip")
    (archive / "download").mkdir()
    (archive / "download" / "mine.txt").write_text("keep")
    report = ingest_zip(session, settings, archive, zip_path)
    assert "was not unpacked from this zip" in report.lines[0].message
    assert [p.name for p in (archive / "download").iterdir()] == ["mine.txt"]
    assert sorted(p.name for p in archive.iterdir()) == ["download"]


def test_a_changed_zip_replaces_its_folder(
    session: Session,
    settings: Settings,
    archive: Path,
    downloads: Path,
    tmp_path: Path,
    make_product: MakeProduct,
):
    make_download(tmp_path / "tree", make_product)
    zip_path = zip_tree(tmp_path / "tree", downloads / "download.zip")
    ingest_zip(session, settings, archive, zip_path)
    (tmp_path / "tree" / "notes.txt").write_text("added")
    zip_tree(tmp_path / "tree", zip_path)
    report = ingest_zip(session, settings, archive, zip_path)
    assert report.errors == []
    assert (archive / "download" / "notes.txt").read_text() == "added"
    assert sorted(p.name for p in archive.iterdir()) == ["download"]
