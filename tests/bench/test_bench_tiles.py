"""Benchmark: the catalog map's and the pair page's endpoints over real HTTP (uvicorn on
127.0.0.1), with the figures printed for the README.

- ``GET /api/footprints`` over a catalog of 10 000 synthetic footprints (target: under
  300 ms), and its 304 revalidation;
- image tiles at random zooms and positions over a demo-size image (1200 x 1600 of noise,
  the worst case for PNG compression): p95 of 500 requests (target: at most 100 ms), and
  the browse pyramid's build time;
- ``POST /api/pairs/{id}/propose-window`` on the demo archive (target: about 2 s for a
  2048-pixel window; demo images are 1200 x 1600, so their largest windows are timed).

Run with `make bench` or `.venv/bin/python -m pytest -q -s tests/bench/test_bench_tiles.py`.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import numpy as np
import pytest
from sqlalchemy import update
from sqlalchemy.orm import Session

from pipeline.formats.pds4 import read_label
from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.footprints import polar_track_views
from pipeline.synthetic.presets import preset
from server.catalog.browse import browse_folder, build_pyramid
from server.catalog.ingest import ingest_paths
from server.core.db import make_engine, make_sessionmaker, upgrade_to_head
from server.core.models import Product, utc_now
from server.core.settings import sqlite_url
from test_bench_pairs import _free_port, _wait_until_up, product_row

CATALOG_SIZE = 10_000
TILE_REQUESTS = 500
REPEATS = 20


def _catalog(data_dir: Path, archive: Path | None = None) -> str:
    """Migrate the data directory's catalog and ingest ``archive`` with its pyramids."""
    url = sqlite_url(data_dir / "catalog.sqlite")
    upgrade_to_head(url)
    if archive is not None:
        engine = make_engine(url)
        with make_sessionmaker(engine)() as session:
            report = ingest_paths(session, [archive], [archive], browse_dir=browse_folder(data_dir))
            assert not report.errors, report.errors
        engine.dispose()
    return url


@contextmanager
def _serve(data_dir: Path, archive: Path | None = None) -> Iterator[httpx.Client]:
    """A client of uvicorn serving the data directory (and the archive root) on loopback."""
    port = _free_port()
    env = dict(os.environ, OHRC_DATA_DIR=str(data_dir), OHRC_ARCHIVE_ROOTS=str(archive or data_dir))
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "uvicorn",
            "server.api.app:create_app",
            "--factory",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--log-level",
            "warning",
        ],
        env=env,
    )
    try:
        base = f"http://127.0.0.1:{port}"
        _wait_until_up(base, timeout_s=120.0)  # imports take long on a loaded machine
        with httpx.Client(base_url=base, timeout=30.0) as client:
            yield client
    finally:
        server.terminate()
        server.wait(timeout=10)


def _timed(client: httpx.Client, method: str, url: str, **kwargs) -> tuple[float, httpx.Response]:
    """Milliseconds of one request, and its response."""
    started = time.perf_counter()
    response = client.request(method, url, **kwargs)
    return 1e3 * (time.perf_counter() - started), response


@pytest.fixture
def footprint_api(tmp_path: Path) -> Iterator[tuple[httpx.Client, Session]]:
    """uvicorn over a catalog of 10 000 label-only synthetic footprints, and a session on
    that catalog."""
    engine = make_engine(_catalog(tmp_path))
    with make_sessionmaker(engine)() as session:
        session.add_all(map(product_row, polar_track_views(CATALOG_SIZE, seed=1)))
        session.commit()
        with _serve(tmp_path) as client:
            yield client, session
    engine.dispose()


def test_footprints_of_ten_thousand_products(footprint_api: tuple[httpx.Client, Session]):
    client, session = footprint_api
    client.get("/api/footprints")  # warm-up
    built, kept, revalidated = [], [], []
    for k in range(REPEATS):
        session.execute(
            update(Product).where(Product.id == f"synfp_{k:06d}").values(updated_at=utc_now())
        )  # a new catalog version
        session.commit()
        for timings in (built, kept):
            ms, response = _timed(client, "GET", "/api/footprints")
            assert response.status_code == 200
            timings.append(ms)
        ms, answer = _timed(
            client, "GET", "/api/footprints", headers={"If-None-Match": response.headers["etag"]}
        )
        assert answer.status_code == 304
        revalidated.append(ms)
    assert response.content.count(b'"type":"Feature"') == CATALOG_SIZE
    print(
        f"\nGET /api/footprints, {CATALOG_SIZE} products ({len(response.content) / 1e6:.1f} "
        f"MB), median (max) of {REPEATS}: after a catalog change {statistics.median(built):.0f}"
        f" ({max(built):.0f}) ms, then {statistics.median(kept):.0f} ({max(kept):.0f}) ms; "
        f"304 revalidation {statistics.median(revalidated):.1f} ms"
    )
    assert statistics.median(built) < 300.0


@pytest.fixture
def tile_api(tmp_path: Path, make_product) -> Iterator[tuple[httpx.Client, str]]:
    """uvicorn over a catalog of one 1200 x 1600 noise image with its pyramid; its id."""
    archive = tmp_path / "archive"
    label = make_product(archive, lines=1600, samples=1200)
    started = time.perf_counter()
    build_pyramid(read_label(label), tmp_path / "alone.tif")
    print(f"\nbrowse pyramid of a 1200 x 1600 image: {time.perf_counter() - started:.3f} s")
    (tmp_path / "data").mkdir()
    _catalog(tmp_path / "data", archive)
    with _serve(tmp_path / "data", archive) as client:
        yield client, label.stem


def test_tile_latency(tile_api: tuple[httpx.Client, str]):
    client, product_id = tile_api
    info = client.get(f"/api/products/{product_id}/tiles").json()
    rng = np.random.default_rng(0)
    timings = []
    for _ in range(TILE_REQUESTS):
        z = int(rng.integers(0, info["max_zoom"] + 1))
        span = 256 * info["resolutions"][z]
        x = int(rng.integers(0, -(-info["width"] // span)))
        y = int(rng.integers(0, -(-info["height"] // span)))
        ms, response = _timed(client, "GET", f"/api/products/{product_id}/tiles/{z}/{x}/{y}.png")
        assert response.status_code == 200, response.text
        timings.append(ms)
    p95 = float(np.percentile(timings, 95))
    print(
        f"tiles of a 1200 x 1600 image (zoom 0..{info['max_zoom']}), {TILE_REQUESTS} random "
        f"requests: p95 {p95:.1f} ms, median {statistics.median(timings):.1f} ms, "
        f"max {max(timings):.1f} ms"
    )
    assert p95 <= 100.0


@pytest.fixture(scope="module")
def demo_api(tmp_path_factory) -> Iterator[httpx.Client]:
    """uvicorn over the catalogued demo archive."""
    out = tmp_path_factory.mktemp("demo_tiles")
    build_archive(preset("demo"), out)
    (out / "data").mkdir()
    _catalog(out / "data", out / "archive")
    with _serve(out / "data", out / "archive") as client:
        yield client


def test_propose_window_on_the_demo_archive(demo_api: httpx.Client):
    pairs = demo_api.get("/api/pairs", params={"status": "all", "limit": 4}).json()["items"]
    first, _ = _timed(
        demo_api,
        "POST",
        f"/api/pairs/{pairs[0]['id']}/propose-window",
        json={"left_window": [0, 0, 64, 64]},
    )
    print(f"\npropose-window, first request of the server: {first:.0f} ms")
    lines = []
    for pair in pairs:
        left = demo_api.get(f"/api/products/{pair['left_id']}").json()
        for window in ([100, 100, 1024, 1024], [0, 0, left["samples"], left["lines"]]):
            ms, response = _timed(
                demo_api,
                "POST",
                f"/api/pairs/{pair['id']}/propose-window",
                json={"left_window": window},
            )
            assert response.status_code == 200, response.text
            lines.append((window[2] * window[3], ms, response.json()["method"]))
    for pixels, ms, method in lines:
        print(f"propose-window, {pixels / 1e6:.2f} Mpx window: {ms:.0f} ms ({method})")
    assert max(ms for _, ms, _ in lines) < 2000.0
