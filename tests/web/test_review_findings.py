"""The review page as a lunar scientist needs it, in Chromium at 1440 x 900 on a finished
job (issue 18): it leads with the geolocation correction the align stage applied, beside
the residual offset (finding 2); profiles are drawn and charted without scrolling, with
the chart's cursor marked on the map, lon/lat in the CSV, the reference named by its file
and no duplicate element id (finding 8); the comparison sliders act only in their mode;
named downloads with a GDAL recipe; the landing-site hazard map with a landing ellipse;
and the 3D view's port stated. Screenshots go to docs/screenshots/."""
from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path
from urllib.parse import urlparse

import httpx
import numpy as np
import pytest
import rasterio
from PIL import Image
from pyproj import CRS

from live import REPO_ROOT
from test_review_page import click_profile, finished_job  # noqa: F401 (its job fixture)

DOCS_SCREENSHOTS = REPO_ROOT / "docs" / "screenshots"
VIEWPORT = {"width": 1440, "height": 900}


@pytest.fixture
def wide(page):
    """The test page at 1440 x 900 (the screens of issue 18)."""
    page.set_viewport_size(VIEWPORT)
    return page


def _open_review(page, base: str, job_id: str) -> dict:
    page.goto(f"{base}/review.html?job={job_id}")
    page.wait_for_selector("body[data-ready]", timeout=30_000)
    assert page.locator("#alert").is_hidden(), page.inner_text("#alert")
    page.wait_for_function("Number(document.querySelector('#dem-map').dataset.rendered || 0) > 0",
                           timeout=30_000)
    return httpx.get(f"{base}/api/dems/{page.input_value('#dem-select')}").json()


def _in_viewport(page, selector: str) -> bool:
    box = page.locator(selector).bounding_box()
    return box is not None and box["y"] >= 0 and box["y"] + box["height"] <= VIEWPORT["height"]


def _scroll_y(page) -> float:
    return page.evaluate("window.scrollY")


def test_finding_2_the_review_leads_with_the_applied_geolocation_shift(live_server, finished_job, wide):
    dem = _open_review(wide, live_server.base, finished_job)
    done = json.loads((live_server.data_dir / "jobs" / finished_job / "70-align" / "done.json").read_text())
    figures = done["figures"]
    assert _in_viewport(wide, "#geolocation")
    assert wide.locator("#geolocation").bounding_box()["y"] < wide.locator("#dem-map").bounding_box()["y"]
    lead = wide.inner_text("#geolocation-lead")
    if figures["aligned"]:
        shown = wide.inner_text("#geolocation-figures [data-figure='horizontal']")
        assert shown == f"{figures['horizontal_shift_m']:.1f} m"
        vertical = wide.inner_text("#geolocation-figures [data-figure='vertical']")
        assert vertical == f"{figures['translation_m'][2]:.1f} m"
        assert wide.inner_text("#geolocation-figures [data-figure='confidence']").startswith(
            f"{figures['coarse_confidence']:.2f}")
        residual = dem["validation"]["horizontal_offset"]["magnitude_m"]
        assert wide.inner_text("#geolocation-figures [data-figure='residual']") == f"{residual:.3f} m"
        assert f"{figures['horizontal_shift_m']:.1f} m" in lead and f"{residual:.3f} m" in lead
    else:
        assert "Not aligned" in lead
    DOCS_SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    wide.screenshot(path=str(DOCS_SCREENSHOTS / "review-geolocation.png"))


def test_finding_8_profiles_are_drawn_and_charted_without_scrolling(live_server, finished_job, wide,
                                                                     tmp_path):
    dem = _open_review(wide, live_server.base, finished_job)
    ids = wide.evaluate("[...document.querySelectorAll('[id]')].map((e) => e.id)")
    assert len(ids) == len(set(ids)), sorted(i for i in ids if ids.count(i) > 1)
    assert _in_viewport(wide, "#draw-profile") and _in_viewport(wide, "#dem-map")
    wide.click("#draw-profile")
    click_profile(wide)
    wide.wait_for_selector("#profile-chart svg path[data-series='dem']", timeout=30_000)
    assert _scroll_y(wide) == 0, "drawing scrolled the page"
    assert _in_viewport(wide, "#profile-chart svg")
    vertices = wide.input_value("#line-text").split(";")
    assert len(vertices) == 3, "the clicks did not all land on the DEM map"

    # The chart's cursor moves a marker along the transect on the map.
    chart = wide.locator("#profile-chart svg").bounding_box()
    positions = []
    for fx in (0.25, 0.6, 0.9):
        wide.mouse.move(chart["x"] + fx * chart["width"], chart["y"] + 0.3 * chart["height"])
        cursor = wide.get_attribute("#dem-map", "data-profile-cursor")
        assert cursor, "no marker on the map for the chart's cursor"
        positions.append([float(v) for v in cursor.split()])
    distances = [p[2] for p in positions]
    assert distances == sorted(distances) and distances[0] < distances[-1]
    line = np.array([[float(v) for v in vertex.split()] for vertex in vertices])
    for x, y, _ in positions:  # each marker lies on the drawn polyline
        gaps = []
        for a, b in zip(line[:-1], line[1:]):
            t = np.clip(np.dot([x, y] - a, b - a) / np.dot(b - a, b - a), 0, 1)
            gaps.append(np.hypot(*([x, y] - (a + t * (b - a)))))
        assert min(gaps) < 0.05
    wide.mouse.move(5, 5)
    assert wide.get_attribute("#dem-map", "data-profile-cursor") is None

    reference = Path(httpx.get(f"{live_server.base}/api/reference-dtms").json()[0]["path"]).name
    status = wide.inner_text("#profile-status")
    assert "dtm:" not in status
    assert dem["reference_label"] in status and dem["reference_label"].endswith(".tif"), (status, reference)

    with wide.expect_download() as download:
        wide.click("#export-csv")
    saved = tmp_path / download.value.suggested_filename
    download.value.save_as(saved)
    records = list(csv.DictReader(saved.open()))
    assert {"distance_m", "x", "y", "lon", "lat"} <= set(records[0])
    lon, lat = float(records[0]["lon"]), float(records[0]["lat"])
    box_ll = dem["lonlat"]
    assert box_ll["lon_min"] - 1e-3 <= lon <= box_ll["lon_max"] + 1e-3
    assert box_ll["lat_min"] - 1e-3 <= lat <= box_ll["lat_max"] + 1e-3
    assert _scroll_y(wide) == 0


def test_comparison_sliders_act_only_in_their_mode(live_server, finished_job, wide):
    _open_review(wide, live_server.base, finished_job)
    enabled = lambda: (wide.is_enabled("#swipe"), wide.is_enabled("#opacity"))  # noqa: E731
    assert enabled() == (False, False)
    wide.select_option("#compare-mode", "swipe")
    assert enabled() == (True, False)
    wide.select_option("#compare-mode", "blend")
    assert enabled() == (False, True)
    wide.select_option("#compare-mode", "side")
    assert enabled() == (False, False)


def test_named_downloads_and_the_gdal_recipe(live_server, finished_job, wide, tmp_path):
    dem = _open_review(wide, live_server.base, finished_job)
    job = httpx.get(f"{live_server.base}/api/jobs/{finished_job}").json()
    window = "-".join(str(v) for v in job["spec"]["left_window"])
    names = wide.eval_on_selector_all("#download-list a", "(links) => links.map((a) => a.download)")
    assert f"pair{job['pair_id']}_{window}_dem.tif" in names
    assert any(name.endswith("_ortho.tif") for name in names)
    assert any(name.endswith("_difference.tif") for name in names)
    with wide.expect_download() as download:
        wide.click("#download-list a[data-layer='dem']")
    assert download.value.suggested_filename == f"pair{job['pair_id']}_{window}_dem.tif"
    path = tmp_path / "dem.tif"
    download.value.save_as(path)
    with rasterio.open(path) as src:
        assert (src.height, src.width) == (dem["height"], dem["width"])
        assert "Moon" in CRS.from_wkt(src.crs.to_wkt()).datum.name
    recipe = wide.inner_text("#gdal-recipe")
    assert "GDAL_HTTP_HEADERS=" in recipe and "Authorization: Bearer" in recipe
    assert f"/vsicurl/{live_server.base}/api/dems/" in recipe and recipe.endswith("/download/dem")


def test_the_hazard_map_and_a_landing_ellipse(live_server, finished_job, wide):
    _open_review(wide, live_server.base, finished_job)
    wide.locator(".hazard-panel").scroll_into_view_if_needed()
    before = np.asarray(Image.open(io.BytesIO(wide.locator("#hazard-map").screenshot())).convert("RGB"),
                        dtype=np.int16)
    wide.fill("#hazard-slope", "10")
    wide.click("#hazard-run")
    wide.wait_for_selector("#hazard-figures[data-state='done'], #alert:not([hidden])", timeout=30_000)
    assert wide.locator("#alert").is_hidden(), wide.inner_text("#alert")
    assert wide.locator("#hazard-table tr[data-baseline]").count() == 2
    assert wide.locator("#hazard-legend [data-code]").count() == 4
    wide.click("#draw-ellipse")
    box = wide.locator("#hazard-map").bounding_box()
    wide.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    wide.wait_for_function(
        "document.querySelector('#hazard-figures [data-figure=ellipse_safe]').textContent.includes('safe of')",
        timeout=30_000)
    wide.wait_for_timeout(800)
    after = np.asarray(Image.open(io.BytesIO(wide.locator("#hazard-map").screenshot())).convert("RGB"),
                       dtype=np.int16)
    assert np.abs(after - before).mean() > 3, "the hazard overlay is not drawn"
    shares = wide.inner_text("#hazard-figures [data-figure='ellipse_safe']")
    assert "%" in shares
    exports = wide.eval_on_selector_all("#hazard-exports a", "(links) => links.map((a) => a.href)")
    assert any("layer=hazard" in url for url in exports) and any("layer=slope" in url for url in exports)
    answer = httpx.get(next(url for url in exports if "layer=hazard" in url))
    assert answer.status_code == 200
    with rasterio.open(io.BytesIO(answer.content)) as src:
        codes = src.read(1)
        assert set(np.unique(codes)) <= {0, 1, 2, 3, 255}
    DOCS_SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    wide.screenshot(path=str(DOCS_SCREENSHOTS / "review-hazards.png"))


def test_the_3d_view_port_is_stated(live_server, finished_job, wide):
    _open_review(wide, live_server.base, finished_job)
    with wide.context.expect_page(timeout=60_000) as opened:
        wide.click("#view3d")
    viewer = opened.value
    viewer.wait_for_url("http://**", timeout=60_000)
    link = wide.locator("#view3d-link")
    link.wait_for(timeout=60_000)
    port = urlparse(viewer.url).port
    assert link.inner_text() == str(port) == urlparse(link.get_attribute("href")).netloc.split(":")[1]


def test_a_dem_is_validated_later_from_the_review_page(live_server, finished_job, wide):
    _open_review(wide, live_server.base, finished_job)
    wide.locator("#validate-run").scroll_into_view_if_needed()
    wide.click("#validate-run")
    wide.locator("#validate-job").wait_for(timeout=30_000)
    job_id = wide.get_attribute("#validate-job", "href").split("id=")[1]
    deadline = time.monotonic() + 600
    while (job := httpx.get(f"{live_server.base}/api/jobs/{job_id}").json())["state"] not in (
            "succeeded", "failed", "cancelled"):
        assert time.monotonic() < deadline, "the validation job did not finish"
        time.sleep(1.0)
    assert job["state"] == "succeeded", job["error_message"]
    assert job["spec"]["reference_dtm"]
    ran = {stage["name"] for stage in job["stages"] if stage["state"] == "done"}
    assert {"align", "validate"} <= ran
    dems = [d for d in httpx.get(f"{live_server.base}/api/dems").json() if d["job_id"] == job_id]
    validated = httpx.get(f"{live_server.base}/api/dems/{dems[0]['id']}").json()
    assert validated["validation"]["native"]["rmse"] > 0
