"""The DEM review page in Chromium on a finished small job: from the job's "Review" link,
the DEM's and the reference's hillshades side by side in one view, the swipe showing the
reference right of the divide, the validation figures, a profile drawn by clicks charted
with both series and its RMSE, its CSV and PNG exports, saving it, and a server refusal
shown with the server's message."""
from __future__ import annotations

import csv
import io
import time

import httpx
import numpy as np
import pytest
from PIL import Image

from live import screenshot

JOB_TIMEOUT_S = 600
"""Seconds a test job may take: some ten on an idle machine, minutes on a shared one."""
WINDOW = [0, 32, 256, 256]
MAP_BACKGROUND = (6, 8, 11)
"""The maps' background (#06080b, styles.css) where no layer has a value."""


def _wait_succeeded(base: str, job_id: str) -> None:
    deadline = time.monotonic() + JOB_TIMEOUT_S
    while time.monotonic() < deadline:
        job = httpx.get(f"{base}/api/jobs/{job_id}").json()
        if job["state"] in ("failed", "cancelled"):
            pytest.fail(f"job {job_id} {job['state']}: {job['error_message']}")
        if job["state"] == "succeeded":
            return
        time.sleep(0.5)
    pytest.fail(f"job {job_id} did not finish within {JOB_TIMEOUT_S} s")


@pytest.fixture(scope="module")
def finished_job(live_server) -> str:
    """A whole run (crop..validate) of the mid-latitude pair on a 256 px window, compared
    with that site's NAC DTM: some ten seconds."""
    base = live_server.base
    dtm = next(d for d in httpx.get(f"{base}/api/reference-dtms").json() if "tiny" in d["path"])
    pair = next(p for p in httpx.get(f"{base}/api/pairs").json()["items"]
                if dtm["lat_min"] - 0.05 < p["centroid_lat"] < dtm["lat_max"] + 0.05)
    answer = httpx.post(f"{base}/api/jobs", json={
        "pair_id": pair["id"], "left_window": WINDOW, "reference_dtm": dtm["id"],
        "parameters": {"bundle_max_points": 100}})
    assert answer.status_code == 201, answer.text
    job_id = answer.json()["id"]
    _wait_succeeded(base, job_id)
    return job_id


def click_profile(page) -> None:
    """Click two vertices on the DEM map and double-click a third (drawing is on)."""
    box = page.locator("#dem-map").bounding_box()
    at = lambda fx, fy: (box["x"] + fx * box["width"], box["y"] + fy * box["height"])  # noqa: E731
    for fraction in ((0.3, 0.35), (0.5, 0.5)):
        page.mouse.move(*at(*fraction), steps=5)
        page.mouse.click(*at(*fraction))
        page.wait_for_timeout(300)
    page.mouse.move(*at(0.7, 0.6), steps=5)
    page.mouse.dblclick(*at(0.7, 0.6))


def _map_pixels(page, selector: str) -> np.ndarray:
    """The element's rendering as an RGB array (rows, columns, 3)."""
    return np.asarray(Image.open(io.BytesIO(page.locator(selector).screenshot())).convert("RGB"),
                      dtype=np.int16)


def _renders(page, selector: str) -> int:
    """How many times the map has finished rendering with all its tiles (data-rendered)."""
    return int(page.get_attribute(selector, "data-rendered") or 0)


def _rendered_after(page, selector: str, before: int) -> None:
    page.wait_for_function(f"Number(document.querySelector({selector!r}).dataset.rendered || 0) > {before}",
                           timeout=30_000)


def test_review_a_finished_job(live_server, finished_job, page, tmp_path):
    base = live_server.base
    page.goto(f"{base}/jobs.html?id={finished_job}")
    page.wait_for_selector("#job-detail[data-state='succeeded']")
    page.click("#review-job")
    page.wait_for_url("**/review.html?*")
    page.wait_for_selector("body[data-ready]", timeout=30_000)
    assert page.locator("#alert").is_hidden(), page.inner_text("#alert")
    dem_id = page.input_value("#dem-select")
    assert dem_id.startswith(f"job:{finished_job}:")
    assert f"dem={dem_id}".replace(":", "%3A") in page.url
    dem = httpx.get(f"{base}/api/dems/{dem_id}").json()

    # Hillshades side by side, in one shared view: both maps hold relief, and they differ.
    for selector in ("#dem-map", "#reference-map", "#difference-map"):
        _rendered_after(page, selector, 0)
    left, right = _map_pixels(page, "#dem-map"), _map_pixels(page, "#reference-map")
    assert left.shape == right.shape
    for pixels in (left, right):
        assert pixels.std() > 10, "a map shows no relief"
    screenshot(page, "review")
    assert page.locator("#style-legend figure[data-style='hillshade']").count() == 1
    assert page.locator("#difference-legend figure[data-style='difference']").count() == 1

    # The validation figures are the job's.
    rmse = dem["validation"]["native"]["rmse"]
    assert page.inner_text("#validation-table tr[data-figure='rmse'] td") == f"{rmse:.3f} m"
    offset = dem["validation"]["horizontal_offset"]["magnitude_m"]
    assert page.inner_text("#validation-table tr[data-figure='offset'] td") == f"{offset:.3f} m"

    # Swipe at 50 %: left of the divide the DEM, right of it the reference.
    before = _renders(page, "#dem-map")
    page.select_option("#compare-mode", "swipe")
    _rendered_after(page, "#dem-map", before)
    swiped = _map_pixels(page, "#dem-map")
    width = left.shape[1]
    rows = slice(40, left.shape[0] - 40)
    west, east = slice(10, width // 2 - 10), slice(width // 2 + 10, width - 60)
    screenshot(page, "review-swipe")
    assert np.abs(swiped[rows, west] - left[rows, west]).mean() < 1.0
    held = (right[rows, east] != MAP_BACKGROUND).any(axis=2)  # the reference's voids show the DEM
    assert held.mean() > 0.5
    assert np.abs(swiped[rows, east] - right[rows, east])[held].mean() < 1.0
    assert np.abs(swiped[rows, east] - left[rows, east])[held].mean() > 3.0
    screenshot(page, "review-swipe")
    page.select_option("#compare-mode", "side")

    # A profile drawn by clicks: both series charted, with its RMSE.
    page.click("#draw-profile")
    assert page.get_attribute("#draw-profile", "aria-pressed") == "true"
    page.locator("#dem-map").scroll_into_view_if_needed()
    click_profile(page)
    page.wait_for_selector("#profile-chart svg path[data-series='reference']", timeout=30_000)
    for series in ("dem", "reference", "difference"):
        path = page.get_attribute(f"#profile-chart path[data-series='{series}']", "d")
        assert path.startswith("M") and path.count("L") > 20, series
    shown_rmse = float(page.inner_text("#profile-figures [data-figure='rmse']").split()[0])
    assert 0 < shown_rmse < 5
    screenshot(page, "review-profile")

    # The CSV export holds the sampled values, the same as the JSON answer for that line.
    with page.expect_download() as download:
        page.click("#export-csv")
    saved = tmp_path / "profile.csv"
    download.value.save_as(saved)
    records = list(csv.DictReader(saved.open()))
    assert list(records[0]) == ["distance_m", "x", "y", "lon", "lat", "dem_m", "reference_m",
                               "difference_m"]
    samples = int(page.inner_text("#profile-status").split()[0])
    assert len(records) == samples > 20
    heights = [float(r["dem_m"]) for r in records if r["dem_m"]]
    assert len(heights) > 0.8 * samples and np.isfinite(heights).all()
    ref = [float(r["reference_m"]) for r in records if r["reference_m"]]
    diff = [float(r["dem_m"]) - float(r["reference_m"]) for r in records
            if r["dem_m"] and r["reference_m"]]
    assert len(ref) > 0.8 * samples
    assert float(np.sqrt(np.mean(np.square(diff)))) == pytest.approx(shown_rmse, abs=6e-4)

    with page.expect_download() as download:
        page.click("#export-png")
    png = tmp_path / "profile.png"
    download.value.save_as(png)
    with Image.open(png) as chart:
        assert chart.format == "PNG" and chart.width >= 760

    # Saved with the DEM and listed.
    page.fill("#profile-name", "three clicks")
    page.click("#save-profile")
    page.locator("#saved-profiles li", has_text="three clicks").wait_for()
    listed = httpx.get(f"{base}/api/dems/{dem_id}/profiles").json()
    assert [p["name"] for p in listed] == ["three clicks"] and len(listed[0]["line"]) == 3

    # A line off the DEM: the server's reason is shown.
    page.fill("#line-text", "5000 5000; 6000 6000")
    page.press("#line-text", "Enter")
    page.locator("#alert").wait_for()
    assert "does not cross the DEM" in page.inner_text("#alert")


def test_the_3d_action_opens_the_viser_view_of_the_dem(live_server, finished_job, page):
    page.goto(f"{live_server.base}/jobs.html?id={finished_job}")
    page.wait_for_selector("#job-detail[data-state='succeeded']")
    page.click("#review-job")
    page.wait_for_selector("body[data-ready]", timeout=30_000)
    with page.context.expect_page(timeout=60_000) as opened:
        page.click("#view3d")
    viewer = opened.value
    viewer.get_by_text("Vertical exaggeration").wait_for(timeout=60_000)
    viewer.wait_for_timeout(3000)  # the mesh decoded and drawn
    path = screenshot(viewer, "review-3d")
    pixels = np.asarray(Image.open(path).convert("L"), dtype=np.float64)
    scene = pixels[300:900, 300:1000]  # the middle of the view, left of viser's panel
    assert (scene < 250).mean() > 0.2  # the terrain, not the white background, fills it
    assert scene.std() > 20 and len(np.unique(scene.astype(int))) > 50
    assert page.locator("#alert").is_hidden(), page.inner_text("#alert")
