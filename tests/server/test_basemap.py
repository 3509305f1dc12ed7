"""The user basemap (OHRC_BASEMAP): a real lunar GeoTIFF rendered as map tiles through GDAL,
checked against where its features lie (closed form of the tile grid), across the
source's 180 E seam, with its no-data transparent; the XYZ and WMTS (REST, KVP) forms and
bad settings."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import rasterio
from fastapi.testclient import TestClient
from rasterio.transform import from_origin

from pipeline.constants import MOON_RADIUS_M
from server.api.app import create_app
from server.catalog.basemap import BasemapError, parse_basemap, tile_bounds
from server.core.settings import Settings

DEG_M = math.radians(1.0) * MOON_RADIUS_M
"""Metres of a degree of the sphere."""
BRIGHT = [(100.0, 110.0, 20.0, 30.0), (350.0, 355.0, -10.0, 0.0)]
"""Bright boxes (west, east, south, north degrees; the second past the source's 180 E edge,
where its longitudes run -180..180)."""


@pytest.fixture(scope="module")
def mosaic(tmp_path_factory) -> Path:
    """A global 0.25 degree mosaic in a lunar equirectangular CRS centred on 0 E (as LROC
    WAC mosaics are): 20 everywhere, 200 in the BRIGHT boxes, no data (0) south of 80 S."""
    step = 0.25
    lon = -180 + step * (np.arange(1440) + 0.5)
    lat = 90 - step * (np.arange(720) + 0.5)
    lon360 = np.mod(lon, 360)[None, :]
    data = np.full((720, 1440), 20, np.uint8)
    for west, east, south, north in BRIGHT:
        inside = (lon360 > west) & (lon360 < east) & (lat[:, None] > south) & (lat[:, None] < north)
        data[inside] = 200
    data[lat < -80] = 0
    path = tmp_path_factory.mktemp("basemap") / "mosaic.tif"
    profile = {
        "driver": "GTiff", "width": 1440, "height": 720, "count": 1, "dtype": "uint8",
        "nodata": 0, "crs": f"+proj=eqc +lon_0=0 +R={MOON_RADIUS_M:.0f} +units=m +no_defs",
        "transform": from_origin(-180 * DEG_M, 90 * DEG_M, step * DEG_M, step * DEG_M),
    }  # fmt: skip
    with rasterio.open(path, "w", **profile) as out:
        out.write(data, 1)
        out.build_overviews([2, 4])
    return path


def _client(settings: Settings, basemap: str | None) -> TestClient:
    return TestClient(create_app(dataclasses.replace(settings, basemap=basemap)))


def _pixel(lon: float, lat: float, z: int) -> tuple[int, int, int]:
    """(x, row, column) of the tile and pixel holding (lon, lat) at zoom z."""
    span = 180.0 / 2**z
    x, column = divmod((lon / span) * 256, 256)
    y, row = divmod(((90 - lat) / span) * 256, 256)
    assert y == 0 or z > 0
    return int(x), int(row), int(column)


def test_geotiff_tiles_put_the_features_where_they_lie(settings: Settings, mosaic: Path):
    with _client(settings, str(mosaic)) as client:
        (info,) = client.get("/api/footprints/basemaps").json()
        assert info["kind"] == "geotiff" and info["name"] == "mosaic.tif"
        tiles = {}
        for x in (0, 1):
            answer = client.get(f"/api/footprints/basemap/0/{x}/0.png")
            assert answer.status_code == 200 and answer.headers["content-type"] == "image/png"
            tiles[x] = cv2.imdecode(np.frombuffer(answer.content, np.uint8), cv2.IMREAD_UNCHANGED)
        assert tiles[0].shape == (256, 256, 4)
        for west, east, south, north in BRIGHT:
            centre = _pixel((west + east) / 2, (south + north) / 2, 0)
            outside = _pixel(west - 3, (south + north) / 2, 0)
            bright, dark = (tiles[x][row, column, 0] for x, row, column in (centre, outside))
            assert bright == 255 and dark < 10  # stretched: 20 -> 0, 200 -> 255
            # The bright run's middle within half a tile pixel (0.35 degree) of the box's;
            # its edges blurred by the bilinear warp of the 0.5 degree overview.
            x, row, _ = centre
            columns = np.flatnonzero(tiles[x][row, :, 0] > 127)
            span = 180.0 / 256
            middle = 180 * x + span * (columns.min() + columns.max() + 1) / 2
            assert abs(middle - (west + east) / 2) < span / 2
            assert abs(span * len(columns) - (east - west)) < 4 * span
        south_pole = _pixel(90.0, -85.0, 0)
        assert tiles[0][south_pole[1], south_pole[2], 3] == 0  # no data: transparent
        assert tiles[0][128, 128, 3] == 255
        assert client.get("/api/footprints/basemap/0/2/0.png").status_code == 404
        assert client.get("/api/footprints/basemap/3/15/7.png").status_code == 200


def test_xyz_urls_and_bad_settings(settings: Settings, tmp_path: Path):
    url = "https://tiles.example.org/moon/{z}/{x}/{y}.png"
    with _client(settings, url) as client:
        (info,) = client.get("/api/footprints/basemaps").json()
        assert info == {"name": "tiles.example.org", "kind": "xyz", "url": url,
                        "max_zoom": 20, "tile_size": 256, "lon_origin": 0.0}  # fmt: skip
        assert client.get("/api/footprints/basemap/0/0/0.png").status_code == 404
    with _client(settings, None) as client:
        assert client.get("/api/footprints/basemaps").json() == []
        answer = client.get("/api/footprints/basemap/0/0/0.png")
        assert answer.status_code == 404 and "OHRC_BASEMAP" in answer.text
    with _client(settings, str(tmp_path / "missing.tif")) as client:
        answer = client.get("/api/footprints/basemaps")
        assert answer.status_code == 409 and "GeoTIFF path" in answer.text
    with pytest.raises(BasemapError, match="without"):
        parse_basemap("https://example.org/moon.png")
    assert tile_bounds(1, 3, 1) == (270.0, -90.0, 360.0, 0.0)
    with pytest.raises(BasemapError, match="x 0..3, y 0..1"):
        tile_bounds(1, 4, 0)


@pytest.mark.parametrize(
    "url",
    [
        "https://trek.example.org/tiles/Moon/EQ/WAC/1.0.0/default/default028mm"
        "/{TileMatrix}/{TileRow}/{TileCol}.jpg",
        "https://trek.example.org/wmts?SERVICE=WMTS&REQUEST=GetTile&VERSION=1.0.0&LAYER=wac"
        "&STYLE=default&FORMAT=image/jpeg&TILEMATRIXSET=InspireCRS84Quad"
        "&TILEMATRIX={TileMatrix}&TILEROW={TileRow}&TILECOL={TileCol}",
    ],
)
def test_wmts_urls_rest_and_kvp(settings: Settings, url: str):
    with _client(settings, url) as client:
        (info,) = client.get("/api/footprints/basemaps").json()
        assert info == {"name": "trek.example.org", "kind": "wmts", "url": url,
                        "max_zoom": 20, "tile_size": 256, "lon_origin": -180.0}  # fmt: skip
        answer = client.get("/api/footprints/basemap/0/0/0.png")
        assert answer.status_code == 404 and "WMTS URL" in answer.text
    with pytest.raises(BasemapError, match="TileCol"):
        parse_basemap(url.replace("{TileCol}", "7"))
