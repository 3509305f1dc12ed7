"""The catalog map gives context (issue 18, findings 4 and 5, and the basemaps): footprints
visible and named at global zoom, a tooltip and a cursor readout, places found by
longitude and latitude (the API's site=), products by part of their id, the region in
words, the products' own images draped on their footprints and a user basemap (a GeoTIFF
served through the app's tiler)."""
from __future__ import annotations

import io
import math
import re
from urllib.parse import parse_qs, urlparse

import httpx
import numpy as np
import pytest
import rasterio
from PIL import Image
from rasterio.transform import from_origin

from live import start_server, stop_server
from pipeline.constants import MOON_RADIUS_M
from screens import WINDOW, docs_screenshot

ROW = "#pair-table tbody tr"
SITE = (25.0, -13.0)
"""The web scenario's mid-latitude site (three stacked footprints)."""


def _open(page, url: str) -> None:
    page.goto(url)
    page.wait_for_selector("body[data-ready-ms]", timeout=30_000)


def _map_centre(page) -> tuple[float, float]:
    box = page.locator("#map").bounding_box()
    return box["x"] + box["width"] / 2, box["y"] + box["height"] / 2


def _readout(page) -> tuple[float, float]:
    """The cursor readout's longitude (east) and latitude (north positive), degrees (the
    height there follows once the server answers: test_cursor_heights)."""
    text = page.inner_text("#cursor-readout")
    match = re.fullmatch(r"Cursor ([\d.]+)° E, ([\d.]+)° ([NS])( · .+)?", text)
    assert match, text
    return float(match[1]), float(match[2]) * (-1 if match[3] == "S" else 1)


def _rows(page, count: int) -> None:
    page.wait_for_function(f"document.querySelectorAll('{ROW}').length === {count}")


def test_footprints_show_and_name_themselves_at_global_zoom(live_server, page):
    # 15 km per pixel: the whole Moon on the map, the site's 1 km footprints far below a
    # pixel. They must still show as a marker, and say what they are under the pointer.
    _open(page, f"{live_server.base}/?view={SITE[0]},{SITE[1]},15000&proj=equirectangular")
    x, y = _map_centre(page)
    page.mouse.move(x - 200, y - 150)  # off the footprints: no tooltip over the marker
    page.wait_for_timeout(200)
    shot = np.asarray(Image.open(io.BytesIO(page.screenshot(clip={
        "x": x - 10, "y": y - 10, "width": 20, "height": 20}))).convert("RGB"))
    lit = (shot.max(axis=2) > 40).sum()
    assert lit >= 70, f"the site's marker lights {lit} pixels of 400 at global zoom"
    page.mouse.move(x, y)
    tooltip = page.locator("#map-tooltip")
    tooltip.wait_for()
    text = tooltip.inner_text()
    assert "ch2_ohr_" in text and "sun" in text and "+2 more under the pointer" in text
    lon, lat = _readout(page)
    assert abs(lon - SITE[0]) < 0.5 and abs(lat - SITE[1]) < 0.5


def test_a_place_finds_the_pairs_covering_it(live_server, page):
    base = live_server.base
    covering = httpx.get(f"{base}/api/pairs", params={"site": "25,-13"}).json()["total"]
    assert covering == 3
    assert httpx.get(f"{base}/api/pairs", params={"site": "-335,-13"}).json()["total"] == 3
    assert httpx.get(f"{base}/api/pairs", params={"site": "100,50"}).json()["total"] == 0
    refused = httpx.get(f"{base}/api/pairs", params={"site": "25"})
    assert refused.status_code == 422 and "LON,LAT" in refused.text
    _open(page, base + "/")
    _rows(page, 4)
    page.fill("#site", "25, -13")
    page.press("#site", "Enter")
    _rows(page, covering)
    assert parse_qs(urlparse(page.url).query)["site"] == ["25.00000,-13.00000"]
    assert "Pairs covering 25° E, 13° S" in page.inner_text("#site-text")
    view = parse_qs(urlparse(page.url).query)["view"][0].split(",")
    assert abs(float(view[0]) - 25) < 1e-3 and abs(float(view[1]) + 13) < 1e-3
    page.fill("#site", "east")
    page.press("#site", "Enter")
    assert "is not a place" in page.inner_text("#alert")
    page.click("#clear-site")
    _rows(page, 4)

    # A product by part of its id: one match is selected, several are offered.
    products = [f["properties"]["id"] for f in httpx.get(f"{base}/api/footprints").json()["features"]]
    calibrated = [p for p in products if "_ncp_" in p]
    assert len(calibrated) > 1
    page.fill("#product-id", "_ncp_")
    page.press("#product-id", "Enter")
    choices = page.locator("#map-chooser li button")
    choices.first.wait_for()
    assert sorted(choices.evaluate_all("bs => bs.map(b => b.dataset.product)")) == sorted(calibrated)
    choices.first.click()
    page.locator("#product-panel h3").wait_for()
    unique = re.search(r"\d{8}T\d{10}", products[0])[0]
    page.fill("#product-id", unique)
    page.press("#product-id", "Enter")
    page.locator("#product-panel h3", has_text=products[0]).wait_for()

    # The region in words, the API's form in its tooltip.
    _open(page, base + "/?bbox=24.9,-13.1,25.1,-12.9")
    region = page.locator("#region-text")
    assert region.inner_text() == "Region 24.9° E to 25.1° E, 13.1° S to 12.9° S"
    assert region.get_attribute("title").startswith("bbox=24.9,-13.1,25.1,-12.9")


def test_product_imagery_drapes_each_image_on_its_footprint(live_server, browser):
    context = browser.new_context(viewport=WINDOW)
    page = context.new_page()
    try:
        drapes, grids = [], []
        page.on("response", lambda r: drapes.append(r) if "/tiles/0/0/0.png" in r.url else None)
        page.on("response", lambda r: grids.append(r) if "/ground-grid" in r.url else None)
        _open(page, f"{live_server.base}/?view={SITE[0]},{SITE[1]},0.3&proj=equirectangular"
                    "&basemap=imagery&color=processing_level")
        page.wait_for_function("() => document.querySelector('#basemap').value === 'imagery'")
        page.wait_for_timeout(1500)
        assert len({r.url for r in drapes if r.ok}) == 3  # the site's three images
        assert len({r.url for r in grids if r.ok}) == 3  # each shaped by its camera
        x, y = _map_centre(page)
        page.mouse.move(x, y)
        tooltip = page.locator("#map-tooltip")
        tooltip.wait_for()
        assert re.search(r"its camera puts the image \d+ m off this outline",
                         tooltip.inner_text()), tooltip.inner_text()
        page.mouse.move(x + 60, y + 40)
        page.wait_for_timeout(300)
        # Images draped: the map's middle shows terrain texture, not a flat fill.
        shot = np.asarray(Image.open(io.BytesIO(page.screenshot(clip={
            "x": x - 60, "y": y - 60, "width": 120, "height": 120}))).convert("L"), float)
        assert shot.std() > 12
        lon, lat = _readout(page)
        assert abs(lon - SITE[0]) < 0.01 and abs(lat - SITE[1]) < 0.01
        docs_screenshot(page, "catalog-basemap")
    finally:
        context.close()


@pytest.fixture
def basemap_file(tmp_path):
    """A global 1 degree lunar mosaic (equirectangular on 0 E, metres): a bright band from
    20 to 30 E, dark elsewhere."""
    degree = math.radians(1.0) * MOON_RADIUS_M
    lon = np.arange(360) - 180 + 0.5
    data = np.where((np.mod(lon, 360) > 20) & (np.mod(lon, 360) < 30), 220, 40)
    data = np.repeat(data[None, :], 180, axis=0).astype(np.uint8)
    path = tmp_path / "mosaic.tif"
    with rasterio.open(path, "w", driver="GTiff", width=360, height=180, count=1, dtype="uint8",
                       crs=f"+proj=eqc +R={MOON_RADIUS_M:.0f} +units=m +no_defs",
                       transform=from_origin(-180 * degree, 90 * degree, degree, degree)) as out:
        out.write(data, 1)
    return path


def test_a_user_basemap_geotiff_is_served_by_the_app(live_server, browser, basemap_file,
                                                     tmp_path, monkeypatch):
    monkeypatch.setenv("OHRC_BASEMAP", str(basemap_file))
    process, base = start_server(live_server.data_dir, tmp_path / "server.log", "--no-worker")
    context = browser.new_context(viewport=WINDOW)
    page = context.new_page()
    try:
        tiles = []
        page.on("response", lambda r: tiles.append(r) if "/api/footprints/basemap/" in r.url else None)
        _open(page, f"{base}/?view=25,-13,3000&proj=equirectangular&basemap=user")
        page.locator("#basemap option[value='user']", has_text="mosaic.tif").wait_for(state="attached")
        assert page.input_value("#basemap") == "user"
        page.wait_for_timeout(1500)
        assert tiles and all(r.ok for r in tiles)
        x, y = _map_centre(page)
        band = np.asarray(Image.open(io.BytesIO(page.screenshot(clip={
            "x": x - 2, "y": y + 40, "width": 4, "height": 4}))).convert("L"), float)
        # 3 km per pixel: 10 degrees (303 km) either side of 25 E is about 100 pixels.
        outside = np.asarray(Image.open(io.BytesIO(page.screenshot(clip={
            "x": x + 120, "y": y + 40, "width": 4, "height": 4}))).convert("L"), float)
        assert band.mean() > outside.mean() + 80
    finally:
        context.close()
        stop_server(process)


WMTS = ("https://wmts.example.org/wmts?SERVICE=WMTS&REQUEST=GetTile&VERSION=1.0.0&LAYER=wac"
        "&STYLE=default&FORMAT=image/png&TILEMATRIXSET=InspireCRS84Quad"
        "&TILEMATRIX={TileMatrix}&TILEROW={TileRow}&TILECOL={TileCol}")
"""A WMTS basemap as a GetTile (KVP) template; its tiles are answered by the test."""


def _wmts_tile(route) -> None:
    """A grey tile of the WMTS grid (InspireCRS84Quad: columns from 180 W): bright when its
    longitudes hold 25 E, dark otherwise."""
    query = {k.upper(): v[0] for k, v in parse_qs(urlparse(route.request.url).query).items()}
    zoom, column = int(query["TILEMATRIX"]), int(query["TILECOL"])
    span = 180.0 / 2**zoom
    west = -180.0 + column * span
    png = io.BytesIO()
    Image.new("L", (256, 256), 220 if west <= 25.0 < west + span else 40).save(png, "PNG")
    route.fulfill(status=200, content_type="image/png", body=png.getvalue())


def test_a_wmts_basemap_lies_where_its_tile_matrix_puts_it(live_server, browser, tmp_path,
                                                          monkeypatch):
    monkeypatch.setenv("OHRC_BASEMAP", WMTS)
    process, base = start_server(live_server.data_dir, tmp_path / "server.log", "--no-worker")
    context = browser.new_context(viewport=WINDOW)
    asked = []
    context.route("https://wmts.example.org/**", lambda route: (asked.append(route.request.url),
                                                                 _wmts_tile(route)))
    page = context.new_page()
    try:
        _open(page, f"{base}/?view=25,-13,3000&proj=equirectangular&basemap=user")
        page.locator("#basemap option[value='user']", has_text="wmts.example.org").wait_for(
            state="attached")
        page.wait_for_timeout(1500)
        assert asked and all("SERVICE=WMTS&REQUEST=GetTile" in url for url in asked)
        x, y = _map_centre(page)
        shot = lambda dx: np.asarray(Image.open(io.BytesIO(page.screenshot(clip={  # noqa: E731
            "x": x + dx - 2, "y": y + 40, "width": 4, "height": 4}))).convert("L"), float)
        # 3 km per pixel: the bright tile (22.5 to 45 E at zoom 3, 11.25 to 22.5 E at zoom 4
        # and so on) holds the centre, 25 E; 12 degrees (120 pixels) west lies another tile.
        assert shot(0).mean() > shot(-120).mean() + 80
    finally:
        context.close()
        stop_server(process)
