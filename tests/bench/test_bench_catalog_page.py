"""Benchmark: the catalog page with 10 000 footprints (target: interactive within 1 s on
loopback), in Debian's Chromium through Playwright.

"Interactive" is the page's own ``data-ready-ms``: milliseconds from the start of the
navigation until every footprint is drawn (the map's ``rendercomplete`` after the
footprints are added) and the ranked pair table is filled. Each load uses a fresh browser
context (no HTTP cache). Run with `make bench` or
`.venv/bin/python -m pytest -q -s tests/bench/test_bench_catalog_page.py`.
"""

from __future__ import annotations

import statistics
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy.orm import Session

from server.catalog.pairs import rebuild_pairs
from test_bench_pairs import CATALOG_SIZE, catalog  # noqa: F401 (fixture)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "web"))

from live import CHROMIUM, CHROMIUM_ARGS, WEB_DIST, start_server, stop_server  # noqa: E402

LOADS = 5
TARGET_MS = 1000.0
ARRIVALS = """() => Object.fromEntries(performance.getEntriesByType("resource")
    .filter((e) => /\\/api\\/(footprints|pairs)/.test(e.name))
    .map((e) => [e.name.includes("footprints") ? "footprints" : "pairs", e.responseEnd]))"""
"""Milliseconds from the navigation's start until each API answer has arrived."""


@pytest.fixture(scope="module")
def big_catalog(catalog: tuple[Path, Session]) -> Iterator[str]:  # noqa: F811
    """``ohrc serve`` (no job worker: none is needed) over 10 000 label-only footprints on
    polar tracks and their pairs."""
    if not (WEB_DIST / "index.html").is_file():
        pytest.fail(f"{WEB_DIST} holds no build: run `cd web && npm ci && npm run build`")
    data_dir, session = catalog
    rebuild_pairs(session)
    process, base = start_server(data_dir, data_dir / "server.log", "--no-worker")
    try:
        yield base
    finally:
        stop_server(process)


def test_catalog_page_with_ten_thousand_footprints(big_catalog: str):
    from playwright.sync_api import sync_playwright

    ready, arrived, drawn = [], [], None
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        for load in range(LOADS + 1):  # the first load warms the server and the browser
            context = browser.new_context(viewport={"width": 1400, "height": 1000})
            page = context.new_page()
            page.goto(big_catalog + "/")
            page.wait_for_selector("body[data-ready-ms]", timeout=60_000)
            drawn = page.get_attribute("#map", "data-footprints")
            rows = page.locator("#pair-table tbody tr").count()
            if load:
                ready.append(float(page.get_attribute("body", "data-ready-ms")))
                arrived.append(page.evaluate(ARRIVALS))
            context.close()
        browser.close()
    assert drawn == str(CATALOG_SIZE) and rows == 50
    footprints = statistics.median(a["footprints"] for a in arrived)
    pairs = statistics.median(a["pairs"] for a in arrived)
    print(
        f"\ncatalog page, {CATALOG_SIZE} footprints and the first 50 ranked pairs: "
        f"interactive after {statistics.median(ready):.0f} ms (median of {LOADS} loads, "
        f"max {max(ready):.0f} ms; target {TARGET_MS:.0f} ms); the footprints arrive at "
        f"{footprints:.0f} ms, the pairs at {pairs:.0f} ms (medians)"
    )
    assert statistics.median(ready) <= TARGET_MS
