"""The mosaic builder in Chromium on a finished small job: two of the job's DEMs (aligned
to its NAC DTM, so they coincide) ticked and reordered with the keyboard over that NAC, a form problem and a server refusal
shown, the mosaic queued and followed to its end, its result opened on the review page
(from the builder and from the jobs page), screenshots saved."""
from __future__ import annotations

import httpx

from live import screenshot
from test_review_page import _map_pixels, _rendered_after, finished_job  # noqa: F401

MOSAIC_TIMEOUT_MS = 90_000


def _priority(page) -> list[str]:
    """The DEM ids of the priority list, highest first."""
    return page.eval_on_selector_all("#priority-list li[data-dem]",
                                     "items => items.map(item => item.dataset.dem)")


def test_build_a_mosaic_and_review_it(live_server, finished_job, page):  # noqa: F811
    base = live_server.base
    align, offset = f"job:{finished_job}:align", f"job:{finished_job}:offset"
    nac = httpx.get(f"{base}/api/dems/{offset}").json()["reference"]
    assert nac and nac.startswith("dtm:")
    page.goto(f"{base}/mosaic.html")
    page.wait_for_selector("body[data-ready]", timeout=30_000)
    assert page.locator("#alert").is_hidden(), page.inner_text("#alert")
    assert page.get_attribute("header nav a[href='mosaic.html']", "aria-current") == "page"
    assert page.input_value("#blend-px") == "14"
    assert page.locator(f"#dem-table tr[data-dem='{nac}']").count() == 0  # DTMs lie beneath

    # Tick the aligned DEM, then the offset DEM (last, so lowest); move the offset DEM up
    # with the keyboard: its button keeps the focus.
    page.check(f"#dem-table tr[data-dem='{align}'] input[type=checkbox]")
    page.check(f"#dem-table tr[data-dem='{offset}'] input[type=checkbox]")
    assert _priority(page) == [align, offset]
    up = page.locator(f"#priority-list li[data-dem='{offset}'] button[data-step='-1']")
    assert "Move" in up.get_attribute("aria-label") and up.get_attribute("aria-label").endswith(" up")
    up.focus()
    page.keyboard.press("Enter")
    assert _priority(page) == [offset, align]
    focused = page.evaluate("document.activeElement.getAttribute('aria-label')")
    assert focused.startswith("Move ") and focused.endswith(" down")  # "up" is now disabled
    page.select_option("#reference-dtm", nac)

    # A problem of the form, then a refusal only the server can give, in its own words.
    page.fill("#blend-px", "0")
    page.click("#submit-mosaic")
    assert "blending length" in page.inner_text("#form-problem")
    assert page.get_attribute("#blend-px", "aria-invalid") == "true"
    page.fill("#blend-px", "14")
    page.fill("#posting-m", "0.0001")
    page.click("#submit-mosaic")
    page.locator("#alert").wait_for()
    assert "posting_m" in page.inner_text("#alert") and "cells at" in page.inner_text("#alert")
    assert page.locator("#mosaic-result").is_hidden()

    # Queued, followed to its end, with a link to the job.
    page.fill("#posting-m", "")
    page.fill("#mosaic-name", "web-mosaic")
    page.click("#submit-mosaic")
    page.wait_for_selector("#mosaic-result[data-state='succeeded']", timeout=MOSAIC_TIMEOUT_MS)
    assert page.locator("#alert").is_hidden(), page.inner_text("#alert")
    job_id = page.get_attribute("#mosaic-result", "data-job")
    assert page.get_attribute("#mosaic-job-link", "href") == f"jobs.html?id={job_id}"
    job = httpx.get(f"{base}/api/jobs/{job_id}").json()
    assert (job["kind"], job["name"], job["spec"]["dem_ids"], job["spec"]["blend_px"]) == (
        "mosaic", "web-mosaic", [offset, align], 14)
    assert job["spec"]["reference_id"] == nac
    listed = {dem["id"]: dem for dem in httpx.get(f"{base}/api/dems").json()}
    result, top = listed[f"job:{job_id}:mosaic"], listed[offset]
    assert abs(result["width"] - top["width"]) <= 2 and abs(result["height"] - top["height"]) <= 2
    assert result["posting_m"] == top["posting_m"] and result["reference"] == nac
    page.wait_for_selector(f"#dem-table tr[data-dem='job:{job_id}:mosaic']")  # listed now
    screenshot(page, "mosaic-builder")

    # Its review, like any DEM: the mosaic and the NAC drawn.
    page.click("#review-mosaic")
    page.wait_for_url("**/review.html?*")
    page.wait_for_selector("body[data-ready]", timeout=30_000)
    assert page.locator("#alert").is_hidden(), page.inner_text("#alert")
    assert page.input_value("#dem-select") == f"job:{job_id}:mosaic"
    for selector in ("#dem-map", "#reference-map"):
        _rendered_after(page, selector, 0)
        assert _map_pixels(page, selector).std() > 10, f"{selector} shows no relief"
    screenshot(page, "mosaic-review")

    # The jobs page shows the mosaic job, its one stage, and reviews the same DEM.
    page.goto(f"{base}/jobs.html?id={job_id}")
    page.wait_for_selector("#job-detail[data-state='succeeded']")
    stages = page.eval_on_selector_all("#job-timeline li[data-stage]",
                                       "items => items.map(item => item.dataset.stage)")
    assert stages == ["mosaic"]
    page.click("#review-job")
    page.wait_for_url("**/review.html?*")
    page.wait_for_selector("body[data-ready]", timeout=30_000)
    assert page.input_value("#dem-select") == f"job:{job_id}:mosaic"
