"""Reference DTMs: reading their georeferencing by windows, and listing them over the API."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

import pipeline.formats.dtm
from pipeline.errors import DtmError
from pipeline.formats.dtm import read_dtm_info
from pipeline.geometry.geodesy import lonlat_bbox
from tests.server.conftest import LUNAR_SOUTH_POLE, WriteDtm

MOON_METRES_PER_DEGREE = 1737400.0 * 3.141592653589793 / 180.0


def test_info_of_an_equirectangular_dtm(tmp_path: Path, write_dtm: WriteDtm, monkeypatch):
    monkeypatch.setattr(pipeline.formats.dtm, "WINDOW_PIXELS", 64 * 16)  # one block row per window
    west = 10.0 * MOON_METRES_PER_DEGREE
    north = -20.0 * MOON_METRES_PER_DEGREE
    path = write_dtm(
        tmp_path / "eqc.tif", origin=(west, north), size=(64, 48), pixel=5.0, nodata_rows=12
    )
    info = read_dtm_info(path)
    assert (info.width, info.height) == (64, 48)
    assert info.resolution == (5.0, 5.0)
    assert info.bounds == pytest.approx((west, north - 240.0, west + 320.0, north))
    assert info.nodata_fraction == pytest.approx(12 / 48)
    assert info.lonlat.lon_min == pytest.approx(10.0)
    assert info.lonlat.lat_max == pytest.approx(-20.0)
    assert not info.lonlat.crosses_seam
    assert "1737400" in info.crs_wkt


def test_dtm_across_the_seam_gets_lon_min_above_lon_max(tmp_path: Path, write_dtm: WriteDtm):
    west = -0.001 * MOON_METRES_PER_DEGREE
    path = write_dtm(tmp_path / "seam.tif", origin=(west, 0.0), size=(20, 20), pixel=5.0)
    box = read_dtm_info(path).lonlat
    assert box.crosses_seam
    assert box.lon_min == pytest.approx(359.999) and box.lon_max < 0.01


def test_polar_dtm_around_the_pole_covers_every_longitude(tmp_path: Path, write_dtm: WriteDtm):
    path = write_dtm(
        tmp_path / "pole.tif",
        crs=LUNAR_SOUTH_POLE,
        origin=(-500.0, 500.0),
        size=(100, 100),
        pixel=10.0,
    )
    box = read_dtm_info(path).lonlat
    assert (box.lon_min, box.lon_max, box.lat_min) == (0.0, 360.0, -90.0)
    assert box.lat_max < -89.9


@pytest.mark.parametrize(
    "crs, pixel, message",
    [
        (None, 5.0, "has no CRS: assign one with gdal_edit.py -a_srs"),
        ("EPSG:3857", 5.0, "CRS of another body"),
        ("+proj=longlat +R=1737400 +no_defs", 0.001, "not a metric map projection"),
    ],
)
def test_unusable_georeferencing_is_refused(
    tmp_path: Path, write_dtm: WriteDtm, crs, pixel, message
):
    path = write_dtm(tmp_path / "bad.tif", crs=crs, pixel=pixel)
    with pytest.raises(DtmError, match=message):
        read_dtm_info(path)


def test_unreadable_file_is_refused(tmp_path: Path):
    path = tmp_path / "junk.tif"
    path.write_bytes(b"not a tiff")
    with pytest.raises(DtmError, match="not a readable GeoTIFF"):
        read_dtm_info(path)


def test_bbox_of_points_across_the_seam():
    box = lonlat_bbox([359.5, 0.5, 0.4, 359.6], [10.0, 10.0, 11.0, 11.0])
    assert (box.lon_min, box.lon_max, box.lat_min, box.lat_max) == (359.5, 0.5, 10.0, 11.0)


def test_reference_dtms_are_listed(client: TestClient, archive: Path, write_dtm: WriteDtm):
    write_dtm(archive / "b.tif", nodata_rows=24)
    write_dtm(archive / "a.tiff")
    assert client.post("/api/ingest", json={"paths": [str(archive)]}).status_code == 200
    listing = client.get("/api/reference-dtms").json()
    assert [Path(d["path"]).name for d in listing] == ["a.tiff", "b.tif"]
    assert listing[1]["nodata_fraction"] == pytest.approx(0.5)
    assert (listing[0]["width"], listing[0]["height"], listing[0]["resolution_x"]) == (64, 48, 5.0)
    assert listing[0]["lon_min"] == pytest.approx(0.0) and listing[0]["lat_max"] == 0.0
