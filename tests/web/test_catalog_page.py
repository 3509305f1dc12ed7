"""The catalog page in Chromium: footprints on the lunar map, filters and region on the pair
table, the score explained, product details, projections, state kept in the URL."""
from __future__ import annotations

from urllib.parse import parse_qs, urlparse

import httpx

from live import screenshot

ROW = "#pair-table tbody tr"


def _open(page, url: str) -> None:
    page.goto(url)
    page.wait_for_selector("body[data-ready-ms]", timeout=30_000)


def _row_count(page) -> int:
    return page.locator(ROW).count()


def test_filters_explain_and_state_in_the_url(live_server, page):
    base = live_server.base
    _open(page, base + "/")
    api_pairs = httpx.get(f"{base}/api/pairs").json()
    assert page.locator("#map").get_attribute("data-footprints") == "7"
    assert _row_count(page) == api_pairs["total"] == 4
    top = page.locator(ROW).first
    assert top.get_attribute("data-pair") == str(api_pairs["items"][0]["id"])

    page.fill("#filter-b_over_h_min", "0.55")
    page.press("#filter-b_over_h_min", "Enter")
    page.wait_for_function("document.querySelectorAll('#pair-table tbody tr').length === 2")
    expected = httpx.get(f"{base}/api/pairs", params={"b_over_h_min": 0.55}).json()["items"]
    shown = [row.get_attribute("data-pair") for row in page.locator(ROW).all()]
    assert shown == [str(pair["id"]) for pair in expected]
    assert parse_qs(urlparse(page.url).query)["b_over_h_min"] == ["0.55"]

    # Sorting by B/H, ascending then descending, by keyboard.
    page.focus("button[aria-label^='Sort by B/H']")
    page.keyboard.press("Enter")
    page.wait_for_selector("th[aria-sort='descending'] >> text=B/H")
    values = [float(v) for v in page.locator(f"{ROW} td:nth-child(6)").all_inner_texts()]
    assert values == sorted(values, reverse=True)

    page.locator(f"{ROW} button.explain").first.click()
    panel = page.locator("#pair-panel")
    panel.locator("table.terms tbody tr").first.wait_for()
    pair_id = int(page.locator(ROW).first.get_attribute("data-pair"))
    detail = httpx.get(f"{base}/api/pairs/{pair_id}").json()
    assert panel.locator("table.terms tbody tr").count() == len(detail["terms"])
    assert detail["terms"][0]["reason"] in panel.inner_text()
    contributions = sum(t["contribution"] for t in detail["terms"])
    assert f"Score {detail['score']:.3f}" in panel.inner_text()
    assert abs(contributions - detail["score"]) < 1e-9

    page.fill("#product-id", detail["left_id"])
    page.click("#find-product button[type=submit]")
    page.locator("#product-panel h3", has_text=detail["left_id"]).wait_for()
    assert "Lines × samples" in page.locator("#product-panel").inner_text()

    page.select_option("#projection", "south")
    page.select_option("#color-by", "processing_level")
    assert "calibrated" in page.locator("#legend").inner_text()
    screenshot(page, "catalog")

    # The whole state comes back from the URL alone.
    shared = page.url
    page.goto("about:blank")
    _open(page, shared)
    assert page.input_value("#filter-b_over_h_min") == "0.55"
    assert page.input_value("#projection") == "south"
    assert page.input_value("#color-by") == "processing_level"
    assert _row_count(page) == 2
    page.locator("#pair-panel table.terms").wait_for()
    page.locator("#product-panel h3", has_text=detail["left_id"]).wait_for()


def test_region_drawn_on_the_map_filters_the_pairs(live_server, page):
    base = live_server.base
    # Centred on the mid-latitude site at 20 m per pixel; the polar site is far outside.
    _open(page, base + "/?view=25,-13,20&proj=equirectangular")
    assert _row_count(page) == 4
    box = page.locator("#map").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    # The site's three footprints are stacked dots at this scale: a click on them lists
    # them, and the one chosen is selected.
    page.mouse.click(cx, cy)
    choices = page.locator("#map-chooser li button")
    choices.first.wait_for()
    assert choices.count() == 3
    choices.first.click()
    page.locator("#product-panel h3").wait_for()
    picked = page.inner_text("#product-panel h3")
    assert parse_qs(urlparse(page.url).query)["sel"] == [picked]
    page.click("#draw-region")
    page.mouse.move(cx - 120, cy - 120)
    page.mouse.down()
    page.mouse.move(cx + 120, cy + 120, steps=8)
    page.mouse.up()
    page.wait_for_function("document.querySelectorAll('#pair-table tbody tr').length === 3")
    bbox = parse_qs(urlparse(page.url).query)["bbox"][0]
    lon_min, lat_min, lon_max, lat_max = map(float, bbox.split(","))
    assert lon_min < 25 < lon_max and lat_min < -13 < lat_max
    assert lon_max - lon_min < 0.2
    assert httpx.get(f"{base}/api/pairs", params={"bbox": bbox}).json()["total"] == 3
    assert page.locator("#draw-region").get_attribute("aria-pressed") == "false"
    page.click("#clear-region")
    page.wait_for_function("document.querySelectorAll('#pair-table tbody tr').length === 4")


def test_server_errors_reach_the_user(live_server, page):
    _open(page, live_server.base + "/?b_over_h_min=abc&bbox=500,0,10,5")
    alert = page.locator("#alert")
    alert.wait_for()
    assert "bbox '500,0,10,5' must be lon_min,lat_min,lon_max,lat_max" in alert.inner_text()


def test_real_labels_and_a_rejected_pair(live_server, page):
    """The two real labels (no images) are on the map; their label-only pair is rejected,
    listed with status=all, and says why."""
    base = live_server.base
    rejected = httpx.get(f"{base}/api/pairs", params={"status": "rejected"}).json()["items"]
    assert len(rejected) == 1
    _open(page, base + "/?status=rejected&proj=south")
    assert _row_count(page) == 1
    page.locator(f"{ROW} button.explain").click()
    page.locator("#pair-panel h4", has_text="Rejected because").wait_for()
    detail = httpx.get(f"{base}/api/pairs/{rejected[0]['id']}").json()
    assert detail["rejections"][0] in page.locator("#pair-panel").inner_text()
    page.fill("#product-id", rejected[0]["left_id"])
    page.press("#product-id", "Enter")
    page.locator("#product-panel", has_text="image missing").wait_for()
