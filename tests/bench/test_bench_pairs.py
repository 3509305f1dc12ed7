"""Benchmark: the stereo pair table at scale, and the label-only estimate's error.

Run with `make bench`; prints its figures. A synthetic catalog of 10 000 footprints on
polar-orbit tracks (most near the poles) is built into a pair table (at most 10 s); more
products are added one at a time (at most 100 ms each); then GET /api/pairs, served by
uvicorn on 127.0.0.1, returns pages of 50 of 100 000 pairs under filters and sorts (p95
at most 50 ms over real HTTP requests). Last, the label-only estimate is compared with
the ISD geometry and the truth on every pair of the synthetic ``demo`` archive.
"""

from __future__ import annotations

import os
import socket
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import httpx
import numpy as np
import pytest
from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from pipeline.camera import LinescanCamera, load_isd
from pipeline.formats.pds4 import read_label
from pipeline.pairs import View, find_pairs
from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.footprints import label_of, polar_track_views
from pipeline.synthetic.presets import preset
from server.catalog.ingest import FileStamp, ProductFiles, fill_product
from server.catalog.pairs import rebuild_pairs, update_pairs_for
from server.core.db import make_engine, make_sessionmaker, upgrade_to_head
from server.core.models import Pair, Product, utc_now
from server.core.settings import sqlite_url

CATALOG_SIZE = 10_000
API_PAIRS = 100_000
QUERIES = (
    "",
    "b_over_h_min=0.3&b_over_h_max=0.9&sort=-score",
    "overlap_fraction_min=0.5&sort=-convergence_deg",
    "bbox=0,-90,360,-80&sort=-score",
    "status=all&incidence_diff_deg_max=10&sort=time_gap_hours",
    "status=all&bbox=300,-90,60,-60&sort=-b_over_h&offset=500",
    "status=rejected&dem_posting_m_max=0.3&sort=phase1_deg",
    "status=all&sun_azimuth_diff_deg_max=20&time_gap_hours_max=2000&sort=-overlap_fraction",
)
"""Candidates (the default) and all pairs, filtered on indexed-looking and other columns."""
REQUESTS_PER_QUERY = 40


def product_row(view: View) -> Product:
    """A label-only products row for a synthetic footprint, as ingest would record it."""
    label = label_of(view)
    row = Product(id=label.product_id, ingested_at=utc_now())
    fill_product(row, label, ProductFiles(label.label_path, FileStamp(0, 0, "0" * 64), *[None] * 4))
    return row


@pytest.fixture(scope="module")
def catalog(tmp_path_factory) -> Iterator[tuple[Path, Session]]:
    """A data directory whose catalog holds the synthetic footprints (no pairs yet)."""
    data_dir = tmp_path_factory.mktemp("bench_pairs")
    url = sqlite_url(data_dir / "catalog.sqlite")
    upgrade_to_head(url)
    engine = make_engine(url)
    with make_sessionmaker(engine)() as session:
        session.add_all(map(product_row, polar_track_views(CATALOG_SIZE, seed=1)))
        session.commit()
        yield data_dir, session
    engine.dispose()


def test_build_the_pair_table(catalog):
    _, session = catalog
    started = time.perf_counter()
    count = rebuild_pairs(session)
    seconds = time.perf_counter() - started
    candidates = session.scalar(select(func.count()).where(Pair.candidate))
    print(
        f"\npair table of {CATALOG_SIZE} footprints: {count} pairs ({candidates} "
        f"candidates) in {seconds:.2f} s"
    )
    assert count >= API_PAIRS and seconds <= 10.0


def test_add_one_product(catalog):
    _, session = catalog
    add_ms = _add_products(session, count=20)
    print(
        f"\nadding one product: median {statistics.median(add_ms):.1f} ms, "
        f"max {max(add_ms):.1f} ms (20 products near a pole)"
    )
    assert max(add_ms) <= 100.0


def test_serve_pages_of_pairs(catalog):
    data_dir, session = catalog
    session.execute(delete(Pair).where(Pair.id > API_PAIRS))
    session.commit()
    assert session.scalar(select(func.count()).select_from(Pair)) == API_PAIRS
    p95 = _serve_and_time(data_dir)
    print(
        f"\nGET /api/pairs over {API_PAIRS} pairs, pages of 50, {REQUESTS_PER_QUERY} "
        f"requests per query: p95 {max(p95.values()):.1f} ms (per query: "
        f"{', '.join(f'{v:.1f}' for v in p95.values())})"
    )
    assert max(p95.values()) <= 50.0


def _add_products(session: Session, count: int) -> list[float]:
    """Milliseconds to add each of ``count`` new products near a pole (row, pair update
    with its neighbours, commit), after one more to warm the caches up."""
    timings = []
    for view in polar_track_views(count + 1, seed=2, polar_fraction=1.0):
        view = replace(view, product_id=f"new_{view.product_id}")
        started = time.perf_counter()
        row = product_row(view)
        session.add(row)
        update_pairs_for(session, row)
        session.commit()
        timings.append(1e3 * (time.perf_counter() - started))
    return timings[1:]


def _serve_and_time(data_dir: Path) -> dict[str, float]:
    """p95 (ms) of each query, from a uvicorn server on 127.0.0.1 on the catalog."""
    port = _free_port()
    env = dict(os.environ, OHRC_DATA_DIR=str(data_dir))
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
        _wait_until_up(base)
        with httpx.Client(base_url=base, timeout=10.0) as client:
            return {query: _p95(client, f"/api/pairs?limit=50&{query}") for query in QUERIES}
    finally:
        server.terminate()
        server.wait(timeout=10)


def _p95(client: httpx.Client, url: str) -> float:
    client.get(url).raise_for_status()  # warm-up
    timings = []
    for _ in range(REQUESTS_PER_QUERY):
        started = time.perf_counter()
        response = client.get(url)
        timings.append(1e3 * (time.perf_counter() - started))
        assert response.status_code == 200, response.text
        assert len(response.json()["items"]) == 50
    return float(np.percentile(timings, 95))


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _wait_until_up(base: str, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{base}/api/health", timeout=1.0).status_code == 200:
                return
        except httpx.TransportError:
            time.sleep(0.2)
    raise RuntimeError(f"uvicorn did not answer on {base} within {timeout_s} s")


def test_label_only_error_on_the_demo_archive(tmp_path_factory):
    """Label-only B/H and convergence against the ISD geometry (supplied cameras) and the
    truth of the manifest, over every pair of the demo archive."""
    out = tmp_path_factory.mktemp("demo_pairs")
    manifest = build_archive(preset("demo"), out)
    figures = {
        name: _pairs_by_key(out, manifest, with_camera)
        for name, with_camera in (("ISD", True), ("label-only", False))
    }
    figures["truth"] = {frozenset((p["left"], p["right"])): p for p in manifest["pairs"]}
    assert figures["ISD"].keys() == figures["label-only"].keys() == figures["truth"].keys()
    for estimate, reference in (("ISD", "truth"), ("label-only", "truth"), ("label-only", "ISD")):
        bh, theta = np.abs(
            [
                [
                    figures[estimate][k][name] - figures[reference][k][name]
                    for name in ("b_over_h", "convergence_deg")
                ]
                for k in figures["truth"]
            ]
        ).T
        print(
            f"\n{estimate} vs {reference}, {len(bh)} pairs: |dB/H| median "
            f"{np.median(bh):.4f} max {bh.max():.4f}; |dtheta| median {np.median(theta):.3f} "
            f"max {theta.max():.3f} deg"
        )


def _pairs_by_key(out: Path, manifest: dict, with_camera: bool) -> dict[frozenset, dict]:
    """Figures (as dicts) of every pair of the archive, keyed by the two ids in any order."""
    views = []
    for image in manifest["images"]:
        camera = LinescanCamera(load_isd(out / image["label"].replace(".xml", ".json")))
        views.append(
            View.from_label(read_label(out / image["label"]), camera if with_camera else None)
        )
    return {frozenset((f.left_id, f.right_id)): vars(f) for f in find_pairs(views).records()}
