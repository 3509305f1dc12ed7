"""Pairs say what they are (issue 18, findings 1, 3 and 7): rejected pairs marked with
their reasons in the table and on their page, the pair id in the table, a proposal without
a confident match flagged, the covering NAC DTM chosen by default (and the consequence of
none stated), and the pair page's outlines explained by a legend with its two viewers in
line."""
from __future__ import annotations

import httpx

from screens import WINDOW, docs_screenshot

ROW = "#pair-table tbody tr"


def _open(page, url: str, ready: str = "body[data-ready-ms]") -> None:
    page.goto(url)
    page.wait_for_selector(ready, timeout=60_000)


def test_rejected_pairs_are_marked_with_their_reasons(live_server, page):
    base = live_server.base
    everything = httpx.get(f"{base}/api/pairs", params={"status": "all"}).json()["items"]
    rejected = [p for p in everything if not p["candidate"]]
    assert len(rejected) == 1 and rejected[0]["rejections"]
    _open(page, base + "/?status=all")
    page.wait_for_function(f"document.querySelectorAll('{ROW}').length === {len(everything)}")
    for rank, pair in enumerate(everything, start=1):
        row = page.locator(f"{ROW}[data-pair='{pair['id']}']")
        assert row.locator("td").nth(0).inner_text() == str(rank)
        assert row.locator("td").nth(1).inner_text() == str(pair["id"])  # the id, not the rank
        verdict = row.locator("td.verdict").inner_text()
        if pair["candidate"]:
            assert "rejected" not in verdict
        else:
            assert "rejected" in verdict
            assert all(reason in verdict for reason in pair["rejections"])
            assert row.get_attribute("data-candidate") == "false"

    # Its own page warns before anything else is done with it.
    page.goto(f"{base}/pair.html?id={rejected[0]['id']}")
    verdict = page.locator("#pair-verdict")
    verdict.wait_for()
    assert "Rejected pair" in verdict.inner_text()
    assert all(reason in verdict.inner_text() for reason in rejected[0]["rejections"])


def test_a_proposal_without_a_confident_match_is_flagged(live_server, page):
    base = live_server.base
    pair = httpx.get(f"{base}/api/pairs").json()["items"][0]
    whole = [0, 0, 256, 320]  # the whole image: the coarse match has no room to search
    proposal = httpx.post(f"{base}/api/pairs/{pair['id']}/propose-window",
                          json={"left_window": whole}, timeout=60).json()
    assert proposal["warning"], proposal
    _open(page, f"{base}/pair.html?id={pair['id']}&lw={','.join(map(str, whole))}", "body[data-ready]")
    page.wait_for_selector("#proposal[data-proposed]", timeout=60_000)
    warning = page.locator("#proposal-warning")
    warning.wait_for()
    assert "Check the right window" in warning.inner_text()
    assert proposal["warning"] in warning.inner_text()
    page.fill("#left-x", "100")
    page.fill("#left-y", "100")
    page.fill("#left-width", "64")
    page.fill("#left-height", "64")
    page.dispatch_event("#left-height", "change")
    page.wait_for_selector("#proposal-warning", state="hidden", timeout=60_000)


def test_the_covering_dtm_is_the_default_and_none_says_what_it_costs(live_server, page):
    base = live_server.base
    pair = httpx.get(f"{base}/api/pairs", params={"site": "25,-13"}).json()["items"][0]
    (covering,) = [d for d in httpx.get(f"{base}/api/reference-dtms").json()
                   if d["path"].endswith("nac_tiny.tif")]
    _open(page, f"{base}/pair.html?id={pair['id']}", "body[data-ready]")
    assert page.input_value("#reference-dtm") == str(covering["id"])
    assert "aligned to this DTM" in page.inner_text("#dtm-note")
    assert "covers" in page.locator("#reference-dtm option:checked").inner_text()
    page.select_option("#reference-dtm", "")
    note = page.inner_text("#dtm-note")
    assert "align, offset, fill and validate stages are skipped" in note
    assert "geolocation" in note
    assert "dtm=none" in page.url  # kept: a reload keeps the choice
    page.reload()
    page.wait_for_selector("body[data-ready]", timeout=60_000)
    assert page.input_value("#reference-dtm") == ""


def test_the_pair_page_explains_its_outlines_and_lines_up_its_viewers(live_server, browser):
    base = live_server.base
    pair = httpx.get(f"{base}/api/pairs", params={"site": "25,-13"}).json()["items"][0]
    context = browser.new_context(viewport=WINDOW)
    page = context.new_page()
    try:
        _open(page, f"{base}/pair.html?id={pair['id']}&lw=60,80,120,140", "body[data-ready]")
        page.wait_for_selector("#proposal[data-proposed]", timeout=60_000)
        legend = page.locator("#outline-legend")
        entries = legend.locator(".legend-entry")
        assert entries.count() == 3
        text = legend.inner_text()
        for words in ("crop window", "left window through the cameras", "common footprint",
                      "solid", "short dashes", "long dashes"):
            assert words in text
        left, right = (page.locator(f"#{side}-map").bounding_box() for side in ("left", "right"))
        assert abs(left["y"] - right["y"]) < 1 and abs(left["height"] - right["height"]) < 1
        docs_screenshot(page, "pair-legend")
    finally:
        context.close()
