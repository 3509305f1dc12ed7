"""A whole-overlap job from the pair page in Chromium: the "Whole overlap" button sets the
left window to the window covering the common footprint, the estimate names the tiles and
the peak memory, and the jobs page draws each tiled stage's grid, every tile done at the end
(the words for mixed states: web/test/tileGrid.test.ts; the states: test_job_tiles.py)."""
from __future__ import annotations

from urllib.parse import parse_qs, urlparse

import httpx

JOB_TIMEOUT_MS = 180_000

def test_whole_overlap_job_shows_its_tiles(live_server, page):
    base = live_server.base
    pair_id = httpx.get(f"{base}/api/pairs").json()["items"][0]["id"]
    whole = httpx.get(f"{base}/api/pairs/{pair_id}/overlap", timeout=60).json()["whole_window"]
    page.goto(f"{base}/pair.html?id={pair_id}")
    page.wait_for_selector("body[data-ready]", timeout=60_000)
    page.click("#whole-overlap:not([disabled])")
    fields = [int(page.input_value(f"#left-{n}")) for n in ("x", "y", "width", "height")]
    assert fields == whole
    page.wait_for_selector("#proposal[data-proposed]", timeout=60_000)

    page.select_option("#last-stage", "grid")
    page.click("#advanced-parameters summary")
    for name, value in (("tile_px", "128"), ("bundle_max_points", "100")):
        page.fill(f"#param-{name}", value)
        page.dispatch_event(f"#param-{name}", "change")
    columns, rows = (-(-size // 128) for size in whole[2:])  # no remainder under 32 px here
    assert all(size % 128 == 0 or size % 128 >= 32 for size in whole[2:])
    page.wait_for_function(
        f"document.querySelector('#estimate').textContent.includes('{columns * rows} tiles of 128 px')"
    )
    assert "peak memory about" in page.inner_text("#estimate")

    page.click("#submit-job")
    page.wait_for_url("**/jobs.html?id=*", timeout=30_000)
    job_id = parse_qs(urlparse(page.url).query)["id"][0]
    page.wait_for_selector(
        "#job-detail:is([data-state='succeeded'], [data-state='failed'])", timeout=JOB_TIMEOUT_MS
    )
    job = httpx.get(f"{base}/api/jobs/{job_id}").json()
    assert job["state"] == "succeeded", httpx.get(f"{base}/api/jobs/{job_id}/log").text[-3000:]
    page.locator("#tile-grids figure[data-stage='grid'][data-state='done']").wait_for()
    stages = httpx.get(f"{base}/api/jobs/{job_id}/tiles").json()
    assert [s["stage"] for s in stages] == ["stereo", "triangulate", "grid"]
    for stage in stages:
        grid = page.locator(f"#tile-grids figure[data-stage='{stage['stage']}'] rect")
        assert grid.count() == len(stage["tiles"]) == columns * rows
        assert set(grid.evaluate_all("rs => rs.map((r) => r.dataset.state)")) == {"done"}
        caption = page.inner_text(f"#tile-grids figure[data-stage='{stage['stage']}'] figcaption")
        assert f"{columns * rows} of {columns * rows} done" in caption
    assert page.locator("#tile-grids .legend .legend-entry").count() == 4
    ids = page.evaluate("() => [...document.querySelectorAll('[id]')].map((e) => e.id)")
    assert len(ids) == len(set(ids)), "duplicate element ids"
