"""Benchmark: the catalog page with 10 000 footprints (target: interactive within 1 s on
loopback), in Debian's Chromium through Playwright; and the same with a user basemap (a
global GeoTIFF mosaic served through the app's tiler), its pointer readout, tooltip hit test
and panning measured too.

"Interactive" is the page's own ``data-ready-ms``: milliseconds from the start of the
navigation until every footprint is drawn (the map's ``rendercomplete`` after the
footprints are added) and the ranked pair table is filled. Each load uses a fresh browser
context (no HTTP cache). Run with `make bench` or
`.venv/bin/python -m pytest -q -s tests/bench/test_bench_catalog_page.py`.
"""

from __future__ import annotations

import math
import os
import statistics
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin
from sqlalchemy.orm import Session

from pipeline.constants import MOON_RADIUS_M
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


BASEMAP_PX = (2880, 1440)
"""The basemap mosaic's size: 0.125 degree (3.8 km) pixels, global."""
MOVES = 30
LATENCY = """() => {
  const readout = document.querySelector("#cursor-readout");
  window.__moves = [];
  window.__updates = [];
  document.querySelector("#map").addEventListener("pointermove",
    (event) => window.__moves.push(event.timeStamp), { capture: true });
  new MutationObserver(() => window.__updates.push(performance.now()))
    .observe(readout, { childList: true, characterData: true, subtree: true });
}"""
"""Record each pointer move's time and each change of the cursor readout (which the map's
pointer handler writes after its tooltip hit test over every footprint)."""
FRAMES = """() => { window.__frames = [];
  const tick = (t) => { window.__frames.push(t);
    if (window.__frames.length < 600) requestAnimationFrame(tick); };
  requestAnimationFrame(tick); }"""
"""Record the time of every animation frame (up to 600): the longest gap while panning is
the longest the page stops responding."""


@pytest.fixture(scope="module")
def basemap_catalog(big_catalog: str, catalog: tuple[Path, Session]) -> Iterator[str]:  # noqa: F811
    """A second ``ohrc serve`` over the same catalog with OHRC_BASEMAP set to a global
    8-bit mosaic in a lunar equirectangular CRS, with overviews."""
    data_dir, _ = catalog
    width, height = BASEMAP_PX
    degree = math.radians(1.0) * MOON_RADIUS_M
    step = 360.0 / width
    rng = np.random.default_rng(0)
    data = rng.integers(30, 220, (height, width), dtype=np.uint8)
    path = data_dir / "basemap.tif"
    with rasterio.open(path, "w", driver="GTiff", width=width, height=height, count=1,
                       dtype="uint8", tiled=True, crs=f"+proj=eqc +R={MOON_RADIUS_M:.0f} +units=m",
                       transform=from_origin(-180 * degree, 90 * degree, step * degree,
                                             step * degree)) as out:  # fmt: skip
        out.write(data, 1)
        out.build_overviews([2, 4, 8])
    os.environ["OHRC_BASEMAP"] = str(path)
    try:
        process, base = start_server(data_dir, data_dir / "server-basemap.log", "--no-worker")
    finally:
        del os.environ["OHRC_BASEMAP"]
    try:
        yield base
    finally:
        stop_server(process)


def test_catalog_page_with_a_basemap_stays_interactive(basemap_catalog: str):
    from playwright.sync_api import sync_playwright

    ready, latencies, gaps, tiles = [], [], [], []
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        for load in range(LOADS + 1):  # the first load warms the server and the browser
            context = browser.new_context(viewport={"width": 1400, "height": 1000})
            page = context.new_page()
            answered: list = []
            page.on("response", lambda r, seen=answered: "/basemap/" in r.url and seen.append(r))
            page.goto(basemap_catalog + "/?basemap=user")
            page.wait_for_selector("body[data-ready-ms]", timeout=60_000)
            page.wait_for_function("document.querySelector('#basemap').value === 'user'")
            box = page.locator("#map").bounding_box()
            page.evaluate(LATENCY)
            for i in range(MOVES):  # across the map, over the footprints
                page.mouse.move(
                    box["x"] + box["width"] * (0.1 + 0.8 * i / MOVES),
                    box["y"] + box["height"] * (0.3 + 0.4 * i / MOVES),
                )
            moves, updates = page.evaluate("() => [window.__moves, window.__updates]")
            page.evaluate(FRAMES)
            page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
            page.mouse.down()
            page.mouse.move(box["x"] + box["width"] / 4, box["y"] + box["height"] / 3, steps=20)
            page.mouse.up()
            page.wait_for_timeout(500)
            frames = page.evaluate("() => window.__frames")
            if load:
                ready.append(float(page.get_attribute("body", "data-ready-ms")))
                latencies += [u - m for m, u in zip(moves, updates)]
                gaps.append(max(np.diff(frames)))
                tiles.append(sum(r.ok for r in answered))
            context.close()
        browser.close()
    assert min(tiles) > 0, "no basemap tile was served"
    print(
        f"\ncatalog page, {CATALOG_SIZE} footprints over a {BASEMAP_PX[0]} x {BASEMAP_PX[1]} "
        f"GeoTIFF basemap: interactive after {statistics.median(ready):.0f} ms (median of "
        f"{LOADS} loads, max {max(ready):.0f} ms; target {TARGET_MS:.0f} ms); pointer move to "
        f"readout (tooltip hit test included) median {statistics.median(latencies):.1f} ms, "
        f"max {max(latencies):.1f} ms over {len(latencies)} moves; longest frame while "
        f"panning median {statistics.median(gaps):.0f} ms, max {max(gaps):.0f} ms; "
        f"{statistics.median(tiles):.0f} basemap tiles a load"
    )
    assert statistics.median(ready) <= TARGET_MS
    assert max(latencies) <= TARGET_MS and max(gaps) <= TARGET_MS
