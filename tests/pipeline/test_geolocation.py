"""The geolocation check of a camera against a download's longitude/latitude lattice: a
lattice drawn from the real ISD's camera gives no offset, one moved north gives the move;
columns are found by name; malformed lattices are refused naming the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.camera import LinescanCamera, load_isd
from pipeline.camera.geolocation import check_geolocation, read_lattice
from pipeline.errors import AncillaryError, GeometryError
from tests.conftest import ISD_FIXTURE, write_lattice


@pytest.fixture(scope="module")
def camera() -> LinescanCamera:
    """The camera of the real ISD (100 x 100 crop of ch2_ohr_nrp_20251109T1108358871)."""
    return LinescanCamera(load_isd(ISD_FIXTURE))


def test_a_lattice_drawn_from_the_camera_has_no_offset(camera: LinescanCamera, tmp_path: Path):
    lattice = read_lattice(write_lattice(tmp_path / "g_grd.csv", camera))
    assert len(lattice.lines) == 11 * 11  # 0, 10, ..., 90 and the last index, 99
    found = check_geolocation(camera, lattice)
    assert found.points == 121
    assert found.max_m < 1e-3 and found.median_m <= found.max_m


def test_a_lattice_moved_north_gives_the_move(camera: LinescanCamera, tmp_path: Path):
    moved = read_lattice(write_lattice(tmp_path / "g_grd.csv", camera, north_m=25.0))
    found = check_geolocation(camera, moved)
    assert found.median_m == pytest.approx(25.0, abs=0.01)
    assert found.max_m == pytest.approx(25.0, abs=0.01)


def test_columns_are_found_by_their_names(camera: LinescanCamera, tmp_path: Path):
    written = write_lattice(tmp_path / "g_grd.csv", camera)
    rows = [line.split(",") for line in written.read_text().splitlines()]
    reordered = tmp_path / "reordered.csv"
    reordered.write_text("\n".join(",".join(r[i] for i in (3, 2, 1, 0)) for r in rows))
    assert rows[0] == ["Longitude", "Latitude", "Pixel", "Scan"]
    first, second = read_lattice(written), read_lattice(reordered)
    assert (second.lines == first.lines).all() and (second.lon == first.lon).all()


def test_points_outside_the_image_are_left_out(camera: LinescanCamera, tmp_path: Path):
    path = write_lattice(tmp_path / "g_grd.csv", camera)
    path.write_text(path.read_text() + "10.0,-85.0,5000,7\n")  # sample 5000 of a 100-wide crop
    assert check_geolocation(camera, read_lattice(path)).points == 121


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("10.0,-85.0,0,0\n", "names no longitude/lon column"),
        ("Longitude,Latitude,Pixel\n10.0,-85.0,0\n", "names no scan/line column"),
        ("Longitude,Latitude,Pixel,Scan\n10.0,north,0,0\n", "not a longitude/latitude lattice"),
        ("Longitude,Latitude,Pixel,Scan\n", "holds no point"),
        ("Longitude,Latitude,Pixel,Scan\n10.0,-95.0,0,0\n", "latitudes beyond 90"),
    ],
)
def test_malformed_lattices_are_refused(tmp_path: Path, text: str, words: str):
    path = tmp_path / "bad_g_grd.csv"
    path.write_text(text)
    with pytest.raises(AncillaryError, match=words) as caught:
        read_lattice(path)
    assert str(path) in str(caught.value)


def test_a_lattice_of_another_image_is_no_check(camera: LinescanCamera, tmp_path: Path):
    path = tmp_path / "g_grd.csv"
    path.write_text("Longitude,Latitude,Pixel,Scan\n10.0,-85.0,200,300\n")
    with pytest.raises(GeometryError, match="no lattice point lies in the 100 x 100 image"):
        check_geolocation(camera, read_lattice(path))
