"""The live lon/lat/height readout under the cursor (issue 18): on the catalog map the NAC
DTM's height under the pointer, on a review map the shown DEM's, each equal to the raster
sampled at the point the readout names; on the pair page's image viewers the pixel's
ground point through the camera."""

from __future__ import annotations

import re

import httpx
import numpy as np
import pytest
from screens import WINDOW, docs_screenshot

from pipeline.geometry.profile import sample_raster

LONLAT = "+proj=longlat +R=1737400 +no_defs"
HEIGHT = re.compile(r"height (-?\d+\.\d\d) m \(nac_tiny\.tif\)")


@pytest.fixture(scope="module")
def nac(live_server) -> dict:
    """The web scenario's mid-latitude NAC DTM, as the catalog lists it."""
    dtms = httpx.get(f"{live_server.base}/api/reference-dtms").json()
    return next(d for d in dtms if d["path"].endswith("nac_tiny.tif"))


def _centre(dtm: dict) -> tuple[float, float]:
    return (dtm["lon_min"] + dtm["lon_max"]) / 2, (dtm["lat_min"] + dtm["lat_max"]) / 2


def _hover(page, selector: str, dx: float = 13.0, dy: float = 7.0) -> None:
    """Move the pointer onto the element, a little off its centre, and rest there."""
    box = page.locator(selector).bounding_box()
    x, y = box["x"] + box["width"] / 2 + dx, box["y"] + box["height"] / 2 + dy
    page.mouse.move(x - 40, y - 30)
    page.mouse.move(x, y, steps=8)


def _reading(page, selector: str) -> tuple[str, float, float, float | None]:
    """The readout's text, ground lon/lat and height (None: none) once it is answered."""
    page.wait_for_selector(f"{selector}[data-state='done']", timeout=20_000)
    data = page.locator(selector)
    height = data.get_attribute("data-height-m")
    return (
        data.inner_text(),
        float(data.get_attribute("data-lon")),
        float(data.get_attribute("data-lat")),
        float(height) if height else None,
    )


def _raster_height(path: str, lon: float, lat: float) -> float:
    return float(sample_raster(path, np.array([lon]), np.array([lat]), crs=LONLAT)[0])


def test_the_catalog_reads_out_the_nac_height_under_the_cursor(live_server, browser, nac):
    lon, lat = _centre(nac)
    context = browser.new_context(viewport=WINDOW)
    page = context.new_page()
    try:
        page.goto(f"{live_server.base}/?view={lon},{lat},0.2&proj=equirectangular&basemap=imagery")
        page.wait_for_selector("body[data-ready-ms]", timeout=30_000)
        _hover(page, "#map")
        text, at_lon, at_lat, height = _reading(page, "#cursor-readout")
        assert abs(at_lon - lon) < 0.001 and abs(at_lat - lat) < 0.001
        assert height == pytest.approx(_raster_height(nac["path"], at_lon, at_lat), abs=1e-3)
        shown = HEIGHT.search(text)
        assert text.startswith("Cursor ") and shown, text
        assert float(shown[1]) == pytest.approx(height, abs=0.005)
        docs_screenshot(page, "catalog-readout")
        _hover(page, "#map", dx=400)  # off the NAC DTM: no height
        text, *_, height = _reading(page, "#cursor-readout")
        assert height is None and text.endswith("no NAC DTM here")
    finally:
        context.close()


def test_a_review_map_reads_out_the_dems_height(live_server, page, nac):
    dem_id = f"dtm:{nac['id']}"
    page.goto(f"{live_server.base}/review.html?dem={dem_id}")
    page.wait_for_selector("body[data-ready]", timeout=30_000)
    _hover(page, "#dem-map")
    text, lon, lat, height = _reading(page, "#dem-map-readout")
    west, east = nac["lon_min"], nac["lon_max"]
    assert west < lon < east and nac["lat_min"] < lat < nac["lat_max"]
    assert height == pytest.approx(_raster_height(nac["path"], lon, lat), abs=1e-3)
    assert re.fullmatch(r"Cursor .+ · DEM -?\d+\.\d\d m", text), text


def test_the_pair_viewers_read_out_the_pixels_ground_point(live_server, page):
    base = live_server.base
    pair = httpx.get(f"{base}/api/pairs").json()["items"][0]
    page.goto(f"{base}/pair.html?id={pair['id']}")
    page.wait_for_selector("body[data-ready]", timeout=60_000)
    for side in ("left", "right"):
        _hover(page, f"#{side}-map")
        text, lon, lat, height = _reading(page, f"#{side}-map-readout")
        pixel = re.match(r"Pixel (\d+\.\d), (\d+\.\d) · ", text)
        assert pixel, text
        product = httpx.get(f"{base}/api/products/{pair[f'{side}_id']}").json()
        ground = httpx.get(
            f"{base}/api/products/{product['id']}/ground", params={"x": pixel[1], "y": pixel[2]}
        ).json()
        assert (lon, lat) == pytest.approx((ground["lon"], ground["lat"]), abs=1e-4)
        # on the label's footprint within the crop's 3 km geolocation tolerance (0.1 deg)
        assert product["lon_min"] - 0.1 < lon < product["lon_max"] + 0.1
        assert product["lat_min"] - 0.1 < lat < product["lat_max"] + 0.1
        assert (height is None) == text.endswith("on the sphere (no NAC DTM here)")
