"""The scientist's path in Chromium: filter the candidates, open the top pair, drag the left
window on the image, see the proposed right window, edit the windows, save an ROI, submit a
small job, watch it succeed on the jobs page and download its DEM; cancel and retry."""
from __future__ import annotations

from urllib.parse import parse_qs, urlparse

import httpx
import numpy as np
import rasterio
from playwright.sync_api import expect

from live import screenshot
from screens import WINDOW, docs_screenshot
from pipeline.pipelines.stereo import STAGES

JOB_TIMEOUT_MS = 150_000
"""Fewer bundle points: the job's bundle adjustment is its slowest stage."""


def _fields(page, side: str) -> list[int]:
    return [int(page.input_value(f"#{side}-{name}")) for name in ("x", "y", "width", "height")]


def _set_fields(page, side: str, window: list[int]) -> None:
    for name, value in zip(("x", "y", "width", "height"), window):
        page.fill(f"#{side}-{name}", str(value))


def _drag(page, selector: str, start: tuple[float, float], end: tuple[float, float]) -> None:
    """Drag from ``start`` to ``end``, fractions of the element's box."""
    box = page.locator(selector).bounding_box()
    point = lambda f: (box["x"] + f[0] * box["width"], box["y"] + f[1] * box["height"])  # noqa: E731
    page.mouse.move(*point(start))
    page.mouse.down()
    page.mouse.move(*point(end), steps=10)
    page.mouse.up()


def test_draw_propose_submit_watch_download(live_server, page, tmp_path):
    base = live_server.base
    page.goto(base + "/")
    page.wait_for_selector("body[data-ready-ms]")
    page.fill("#filter-b_over_h_min", "0.55")
    page.press("#filter-b_over_h_min", "Enter")
    page.wait_for_function("document.querySelectorAll('#pair-table tbody tr').length === 2")
    top = page.locator("#pair-table tbody tr").first
    pair_id = int(top.get_attribute("data-pair"))
    top.locator("a.open").click()
    page.wait_for_selector("body[data-ready]", timeout=60_000)
    assert f"id={pair_id}" in page.url
    stage_names = page.locator("#first-stage option").all_inner_texts()
    assert stage_names == [stage.name for stage in STAGES]
    pair = httpx.get(f"{base}/api/pairs/{pair_id}").json()
    left_info = httpx.get(f"{base}/api/products/{pair['left_id']}/tiles").json()

    # The left viewer starts in drawing mode: a drag draws the window.
    assert page.get_attribute("#left-draw", "aria-pressed") == "true"
    _drag(page, "#left-map", (0.35, 0.2), (0.65, 0.8))
    page.wait_for_selector("#proposal[data-proposed]", timeout=60_000)
    left = _fields(page, "left")
    assert left[2] > 100 and left[3] > 150
    assert left[0] >= 0 and left[0] + left[2] <= left_info["width"]
    proposal = httpx.post(f"{base}/api/pairs/{pair_id}/propose-window",
                          json={"left_window": left}, timeout=60).json()
    assert _fields(page, "right") == proposal["right_window"]
    query = parse_qs(urlparse(page.url).query)
    assert query["lw"] == [",".join(map(str, left))]

    # Numeric fields drive the window (and the right one follows through the cameras).
    window = [0, 32, 256, 256]
    _set_fields(page, "left", window)
    page.wait_for_function(f"document.querySelector('#proposal').dataset.proposed !== "
                           f"'{','.join(map(str, proposal['right_window']))}'", timeout=60_000)
    assert parse_qs(urlparse(page.url).query)["lw"] == ["0,32,256,256"]

    # Dragging the right window's inside moves it and unlinks it from the left one.
    right_before = _fields(page, "right")
    page.click("#right-zoom")
    page.wait_for_timeout(400)
    _drag(page, "#right-map", (0.5, 0.5), (0.55, 0.5))
    moved = _fields(page, "right")
    assert moved[0] != right_before[0] and moved[2:] == right_before[2:]
    assert not page.is_checked("#follow")
    page.click("#propose")
    page.wait_for_function(f"document.querySelector('#right-x').value !== '{moved[0]}'",
                           timeout=60_000)
    assert page.is_checked("#follow")

    # A window outside the image cannot be submitted; the server refuses it too.
    _set_fields(page, "left", [200, 32, 256, 256])
    assert page.is_disabled("#submit-job")
    assert "exceeds the image width" in page.inner_text("#left-problem")
    refused = httpx.post(f"{base}/api/jobs", json={"pair_id": pair_id,
                                                   "left_window": [200, 32, 256, 256]})
    assert refused.status_code == 422
    assert "left_window" in refused.text
    _set_fields(page, "left", window)
    page.wait_for_selector("#submit-job:not([disabled])")
    page.wait_for_function("document.querySelector('#estimate').textContent.startsWith('About')")

    # Save the windows as an ROI and reuse it.
    page.fill("#roi-name", "whole width")
    page.click("#save-roi")
    page.locator("#rois li", has_text="whole width").wait_for()
    _set_fields(page, "left", [10, 10, 100, 100])
    page.locator("#rois li", has_text="whole width").locator("button", has_text="Use").click()
    assert _fields(page, "left") == window

    page.select_option("#last-stage", "grid")
    page.click("#advanced-parameters summary")
    page.fill("#param-bundle_max_points", "100")
    page.dispatch_event("#param-bundle_max_points", "change")
    screenshot(page, "pair")
    page.set_viewport_size(WINDOW)  # the window of the findings
    page.click("#submit-job")
    page.wait_for_url("**/jobs.html?id=*", timeout=30_000)
    job_id = parse_qs(urlparse(page.url).query)["id"][0]
    spec = httpx.get(f"{base}/api/jobs/{job_id}").json()["spec"]
    assert spec["left_window"] == window and spec["bundle_max_points"] == 100

    page.wait_for_selector("#job-detail[data-state='succeeded']", timeout=JOB_TIMEOUT_MS)
    page.locator("#job-table tr[data-job='%s'] [data-state='succeeded']" % job_id).wait_for()
    page.locator("ol.timeline li.stage-done[data-stage='grid']").wait_for()
    page.locator("table.figures[data-stage='grid']").wait_for(state="attached")
    # The log tail is fetched after the detail that shows the new state: wait for it.
    expect(page.locator("#job-log")).to_contain_text("stage grid: done", timeout=10_000)
    # Results first: the products (the final DEM named for the pair and window) and the
    # headline figures with their units; the raw figures and every file one click away.
    results = page.locator("#results")
    results.locator("tr[data-product='Final DEM']").wait_for()
    assert page.evaluate("() => Boolean(document.querySelector('#results').compareDocumentPosition("
                         "document.querySelector('#job-timeline')) & Node.DOCUMENT_POSITION_FOLLOWING)")
    for product in ("Ortho image", "Error map"):
        results.locator(f"tr[data-product='{product}']").wait_for()
    posting = results.locator("table.key-figures tr[data-figure='posting_m']")
    assert posting.locator("td").last.inner_text() == "m"
    assert not page.locator("#raw-figures").evaluate("d => d.open")
    assert not page.locator("#all-files").evaluate("d => d.open")
    assert page.locator("#all-files a[data-path='60-grid/dem.tif']").is_hidden()
    assert page.evaluate("() => document.documentElement.scrollWidth") <= WINDOW["width"]
    docs_screenshot(page, "jobs-results")
    link = results.locator("a[data-path='60-grid/dem.tif']")
    screenshot(page, "jobs")
    with page.expect_download() as download:
        link.click()
    assert download.value.suggested_filename == f"pair{pair_id}_0-32-256x256_dem.tif"
    saved = tmp_path / "dem.tif"
    download.value.save_as(saved)
    with rasterio.open(saved) as dem:
        heights = dem.read(1, masked=True)
        assert dem.crs is not None and dem.width > 50 and dem.height > 50
        assert heights.count() > 0.5 * heights.size
        assert np.isfinite(heights.compressed()).all()


def test_cancel_and_retry_from_the_jobs_page(live_server, page):
    """A job queued behind another is cancelled and retried from its page; a refused action
    shows the server's reason."""
    base = live_server.base
    pair_id = httpx.get(f"{base}/api/pairs").json()["items"][0]["id"]
    submit = lambda stages: httpx.post(f"{base}/api/jobs", json={  # noqa: E731
        "pair_id": pair_id, "left_window": [0, 0, 64, 64], "stages": stages}).json()["id"]
    # Several blocking jobs ahead, so the worker is still busy when the page cancels.
    blockers = [submit("crop..validate") for _ in range(4)]
    job = submit("crop")
    state = "document.querySelector('#job-detail').dataset.state"
    try:
        page.goto(f"{base}/jobs.html?id={job}")
        page.wait_for_selector("body[data-ready]")
        page.click("#cancel-job")
        page.wait_for_selector("#job-detail[data-state='cancelled']", timeout=30_000)
        page.click("#retry-job")
        page.wait_for_function(f"['queued', 'running', 'succeeded'].includes({state})")
        httpx.post(f"{base}/api/jobs/{job}/cancel")
        page.wait_for_selector("#job-detail[data-state='cancelled']", timeout=30_000)
        assert page.is_disabled("#cancel-job")
        # The button is disabled for a finished job; forced, the server's 409 is shown. Enable
        # and click in one step: the page redraws the detail on every event of the queue.
        page.evaluate("() => { const b = document.querySelector('#cancel-job');"
                      " b.disabled = false; b.click(); }")
        page.locator("#alert").wait_for()
        assert f"Cancel job {job}:" in page.inner_text("#alert")
    finally:
        for stale in (job, *blockers):
            httpx.post(f"{base}/api/jobs/{stale}/cancel")
