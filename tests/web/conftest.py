"""Browser tests: the real app served by uvicorn over a synthetic archive, driven in Debian's
Chromium by Playwright (no browser download). The front end must be built first
(``make test`` does it; by hand: ``cd web && npm ci && npm run build``)."""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from live import (CHROMIUM, CHROMIUM_ARGS, WEB_DIST, LiveServer, ingest, start_server,
                  stop_server, web_scenario)
from pipeline.synthetic.archive import build_archive


@pytest.fixture(scope="session")
def web_dist() -> Path:
    """The built front end; a clear failure when it is missing."""
    if not (WEB_DIST / "index.html").is_file():
        pytest.fail(f"{WEB_DIST} holds no build: run `make test`, or "
                    "`cd web && npm ci && npm run build`")
    return WEB_DIST


@pytest.fixture(scope="session")
def live_server(tmp_path_factory, web_dist, fixtures_dir: Path) -> Iterator[LiveServer]:
    """The app with its embedded worker over the web scenario's archive (inside the data
    directory, where the server may read it) and the two real PDS4 labels (without their
    images): one server for every browser test, since starting one takes seconds."""
    root = tmp_path_factory.mktemp("web")
    data_dir = root / "data"
    build_archive(web_scenario(), data_dir)
    ingest(data_dir, data_dir / "archive", fixtures_dir)
    process, base = start_server(data_dir, root / "server.log")
    try:
        yield LiveServer(base, data_dir)
    finally:
        stop_server(process)


@pytest.fixture(scope="session")
def browser():
    """Debian's Chromium, headless, launched by Playwright (no browser download)."""
    if not CHROMIUM.exists():
        pytest.fail(f"{CHROMIUM} is missing: run `make test`, which installs Debian's chromium")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield browser
        browser.close()


@pytest.fixture
def page(browser):
    """A fresh page (1400 x 1000) whose uncaught script errors fail the test."""
    context = browser.new_context(viewport={"width": 1400, "height": 1000}, accept_downloads=True)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    yield page
    context.close()
    assert not errors, f"script errors on the page: {errors}"
