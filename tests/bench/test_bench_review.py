"""Benchmark: DEM review over real HTTP (uvicorn on 127.0.0.1), figures printed for the
README.

A job DEM of 4096 x 4096 cells at 0.5 m (a rolling surface with 5 cm noise, the worst case
for PNG compression) and its NAC-like reference (2 m posting, another projection):

- hillshade and difference tiles at random zooms, positions and sun azimuths (so that no
  tile comes from the in-memory cache): p95 of TILE_REQUESTS each (target: at most 100 ms);
- a profile of 10 000 samples across the DEM, JSON and CSV (target: at most 200 ms);
- the 3D scene of the whole DEM at the default budget of 500 000 triangles, from the
  request to the scene loaded in the viser server (target: at most 5 s).

Each figure is measured twice: over HTTP (wall clock, what a user waits for on this
machine as loaded as it is: the load average is printed), and in this process as the CPU
time of the thread doing the work (``time.thread_time``: what the request costs, which
is its latency on an idle machine, less the few milliseconds of HTTP). The targets are
checked against the CPU figures, which do not depend on what else the machine runs.

Run with `make bench` or `.venv/bin/python -m pytest -q -s tests/bench/test_bench_review.py`.
"""

from __future__ import annotations

import functools
import os
import socket
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import msgspec
import numpy as np
import pytest

from pipeline.formats.raster import Grid
from server.core.db import make_engine, make_sessionmaker
from server.jobs import queue
from server.review.dems import DemRef
from server.review.maps import render_tile, tile_request
from server.review.profiles import sample_profile, sample_records
from server.review.scene_load import build_scene
from server.review.styles import Style
from server.review.tiles import TileMatrix
from server.review.view3d import Viewer
from test_bench_tiles import _catalog, _serve, _timed

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "server"))
from review_support import dem_grid, waves, write_reference, write_surface  # noqa: E402

SIDE = 4096
POSTING_M = 0.5
TILE_REQUESTS = 300
PROFILE_SAMPLES = 10_000
PROFILE_REPEATS = 20


def noisy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The rolling test surface with 5 cm of reproducible noise (m)."""
    noise = np.random.default_rng(7).normal(0.0, 0.05, np.shape(x))
    return waves(x, y) + noise


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@dataclass(frozen=True)
class Review:
    """The served data: an HTTP client, the DEM's id, its file and its reference's."""

    client: httpx.Client
    dem_id: str
    dem: Path
    reference: Path


def _cpu_ms(work: Callable[[], object]) -> float:
    """CPU milliseconds of this thread doing ``work``."""
    started = time.thread_time()
    work()
    return 1e3 * (time.thread_time() - started)


def _load() -> str:
    return f"load average {os.getloadavg()[0]:.1f}"


@pytest.fixture(scope="module")
def review_api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Review]:
    """uvicorn over a data directory holding one job with a 4096 x 4096 DEM, its reference
    catalogued."""
    root = tmp_path_factory.mktemp("review")
    data_dir, archive = root / "data", root / "archive"
    data_dir.mkdir()
    half = SIDE * POSTING_M / 2
    grid = dem_grid(shape=(SIDE, SIDE), posting=POSTING_M, origin=(-half, half))
    started = time.perf_counter()
    reference = write_reference(archive / "nac.tif", waves, grid, posting=2.0)
    url = _catalog(data_dir, archive)
    engine = make_engine(url)
    with make_sessionmaker(engine)() as session:
        spec = {
            "left": "l.xml",
            "right": "r.xml",
            "left_window": [0, 0, SIDE, SIDE],
            "reference_dtm": str(reference.resolve()),
        }
        job = queue.submit(session, spec, "left", "right")
    engine.dispose()
    stage = data_dir / "jobs" / job.id / "60-grid"
    write_surface(stage / "dem.tif", noisy, grid)
    (stage / "done.json").write_text('{"stage": "grid", "key": "bench", "figures": {}}')
    print(
        f"\n{SIDE} x {SIDE} DEM and its reference written in {time.perf_counter() - started:.1f} s"
    )
    monkey = pytest.MonkeyPatch()
    monkey.setenv("OHRC_VISER_PORT", str(_free_port()))
    try:
        with _serve(data_dir, archive) as client:
            yield Review(client, f"job:{job.id}:grid", stage / "dem.tif", reference)
    finally:
        monkey.undo()


def _random_tiles(max_zoom: int, seed: int) -> Iterator[tuple[int, int, int, float]]:
    """TILE_REQUESTS (z, x, y, sun azimuth) at random, every zoom alike."""
    rng = np.random.default_rng(seed)
    for _ in range(TILE_REQUESTS):
        z = int(rng.integers(0, max_zoom + 1))
        x, y = (int(v) for v in rng.integers(0, 2**z, 2))
        yield z, x, y, round(float(rng.uniform(0, 360)), 3)


def _tiles(review: Review, style: str) -> tuple[list[float], list[float]]:
    """Milliseconds of TILE_REQUESTS tiles over HTTP, and CPU milliseconds of as many
    others rendered in this process."""
    max_zoom = TileMatrix(Grid.of(review.dem)).max_zoom
    wall = []
    for z, x, y, azimuth in _random_tiles(max_zoom, seed=3):
        ms, answer = _timed(
            review.client,
            "GET",
            f"/api/dems/{review.dem_id}/tiles/{z}/{x}/{y}.png",
            params={"style": style, "azimuth": azimuth},
        )
        assert answer.status_code == 200, answer.text
        wall.append(ms)

    def render(z: int, x: int, y: int, azimuth: float) -> None:
        render_tile(
            tile_request(review.dem, review.reference, z, x, y, Style(style, azimuth), "dem")
        )

    cpu = [
        _cpu_ms(functools.partial(render, z, x, y, azimuth))
        for z, x, y, azimuth in _random_tiles(max_zoom, seed=4)
    ]
    return wall, cpu


def _summary(timings: list[float]) -> str:
    p95 = float(np.percentile(timings, 95))
    return (
        f"p95 {p95:.1f} ms, median {statistics.median(timings):.1f} ms, max {max(timings):.1f} ms"
    )


def test_tiles(review_api: Review):
    first, _ = _timed(
        review_api.client,
        "GET",
        f"/api/dems/{review_api.dem_id}/tiles/0/0/0.png",
        params={"style": "difference"},
    )
    print(f"\nfirst difference tile (the DEM's difference scale computed): {first:.0f} ms")
    results = {}
    for style in ("hillshade", "difference"):
        wall, cpu = _tiles(review_api, style)
        results[style] = float(np.percentile(cpu, 95))
        print(
            f"{style} tiles, {TILE_REQUESTS} at random zooms: over HTTP {_summary(wall)} "
            f"({_load()}); CPU {_summary(cpu)}"
        )
    assert max(results.values()) <= 100.0


def test_profile_of_ten_thousand_samples(review_api: Review):
    client, dem_id = review_api.client, review_api.dem_id
    edge = SIDE * POSTING_M / 2 - 1.0
    line = [[-edge, edge], [edge, -edge]]
    spacing = 2 * edge * np.sqrt(2) / (PROFILE_SAMPLES - 1)
    body = {"line": line, "spacing_m": spacing}
    cold, answer = _timed(client, "POST", f"/api/dems/{dem_id}/profile", json=body)
    assert answer.status_code == 200, answer.text
    assert abs(len(answer.json()["samples"]) - PROFILE_SAMPLES) <= 1
    as_json = [
        _timed(client, "POST", f"/api/dems/{dem_id}/profile", json=body)[0]
        for _ in range(PROFILE_REPEATS)
    ]
    as_csv = [
        _timed(client, "POST", f"/api/dems/{dem_id}/profile", json=body, params={"format": "csv"})[
            0
        ]
        for _ in range(PROFILE_REPEATS)
    ]
    crs = Grid.of(review_api.dem).crs
    cpu = [
        _cpu_ms(
            lambda: msgspec.json.encode(
                sample_records(
                    sample_profile(
                        review_api.dem, review_api.reference, np.array(line), spacing, crs
                    ),
                    crs,
                )
            )
        )
        for _ in range(PROFILE_REPEATS)
    ]
    print(
        f"\nprofile of {PROFILE_SAMPLES} samples over HTTP: JSON median "
        f"{statistics.median(as_json):.0f} ms (max {max(as_json):.0f}), CSV median "
        f"{statistics.median(as_csv):.0f} ms (max {max(as_csv):.0f}), first request (DEM "
        f"and reference facts read) {cold:.0f} ms ({_load()}); CPU, sampled and encoded: "
        f"{_summary(cpu)}"
    )
    assert float(np.percentile(cpu, 95)) <= 200.0


def test_view3d_of_a_4096_dem(review_api: Review, tmp_path: Path):
    timings = []
    for _ in range(2):
        ms, answer = _timed(
            review_api.client,
            "POST",
            f"/api/dems/{review_api.dem_id}/view3d",
            json={},
            timeout=120.0,
        )
        assert answer.status_code == 200, answer.text
        timings.append(ms / 1e3)
    shown = answer.json()
    dem = DemRef("mosaic:bench", "mosaic", "bench", review_api.dem)
    viewer = Viewer("127.0.0.1", _free_port())
    try:
        cpu = (
            _cpu_ms(
                lambda: viewer.show(
                    build_scene(dem, review_api.reference, tmp_path, 500_000, "hillshade")
                )
            )
            / 1e3
        )
    finally:
        viewer.stop()
    print(
        f"\n3D scene of {SIDE} x {SIDE}: {shown['faces']} triangles, {shown['vertices']} "
        f"vertices, texture {shown['texture_size']}: ready in {timings[0]:.2f} s (first), "
        f"{timings[1]:.2f} s (again) over HTTP ({_load()}); CPU {cpu:.2f} s"
    )
    assert shown["faces"] <= 500_000 and cpu <= 5.0
