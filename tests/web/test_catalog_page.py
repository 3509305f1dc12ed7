"""The catalog page in a real browser lists what ingest catalogued."""
from __future__ import annotations

from pathlib import Path


def test_page_lists_the_real_products(serve, browser, fixtures_dir: Path, tmp_path: Path):
    base = serve(fixtures_dir)
    page = browser.new_page()
    page.goto(base + "/")
    page.wait_for_selector("#products tbody tr")
    rows = page.locator("#products tbody tr")
    assert rows.count() == 2
    text = page.locator("#products").inner_text()
    assert "ch2_ohr_ncp_20240316T2008014680_d_img_d18" in text
    assert "image missing" in text
    assert page.locator("#status").inner_text() == "2 product(s) in the catalog."
    page.screenshot(path=str(tmp_path / "catalog.png"))
    page.close()
