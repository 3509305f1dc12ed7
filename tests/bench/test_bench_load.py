"""Benchmark: 50 concurrent clients for 30 s against a real ``ohrc serve`` (uvicorn in its
own process, on loopback, an access token configured) while its embedded worker runs
stereo jobs on the tiny archive. Each client (a thread, one HTTP connection of its own)
picks one of the product, pair, job and tile endpoints at random, waits for the answer,
then pauses a random think time (exponential, mean ``THINK_S``: a scientist's browser
panning a viewer and reading a table). The clients arrive over the first ``RAMP_S``; the
requests started in the first ``WARMUP_S`` (new connections, the server's thread pool
growing) are reported apart and left out of the figures, as load tools do. Target: no
error, p99 latency at most 200 ms. A second run without pauses (a closed loop, the most 50
clients can ask) gives the saturation throughput. Run with `make bench` (or `pytest -s
tests/bench/test_bench_load.py`); the figures are printed.
"""
from __future__ import annotations

import os
import random
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

import httpx
import pytest

from pipeline.synthetic import presets
from pipeline.synthetic.archive import build_archive

CLIENTS = 50
SECONDS = 30.0
P99_LIMIT_MS = 200.0
THINK_S = 0.5
RAMP_S = 1.0
WARMUP_S = 3.0
JOBS = 4
TOKEN = "load-benchmark-token-0123456789"
WINDOW = [0, 0, 256, 320]
REPO_ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory):
    """A catalogued tiny archive served by ``ohrc serve`` with its worker; (url, log)."""
    root = tmp_path_factory.mktemp("load")
    build_archive(presets.tiny(), root / "synthetic")
    archive, data = root / "synthetic" / "archive", root / "data"
    env = {**os.environ, "OHRC_API_TOKEN": TOKEN, "OHRC_ARCHIVE_ROOTS": str(archive),
           "OHRC_DATA_DIR": str(data), "OHRC_DASK_WORKERS": "0"}
    env.pop("DATABASE_URL", None)
    cli = [sys.executable, "-m", "server.cli"]
    subprocess.run([*cli, "ingest", str(archive)], env=env, cwd=REPO_ROOT, check=True,
                   stdout=subprocess.DEVNULL)
    port = _free_port()
    log = (root / "server.log").open("w")
    process = subprocess.Popen([*cli, "serve", "--port", str(port)], env=env, cwd=REPO_ROOT,
                               stdout=log, stderr=log)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            if httpx.get(f"{url}/api/health", timeout=1).status_code == 200:
                break
        except httpx.TransportError:
            pass
        assert process.poll() is None and time.monotonic() < deadline, "the server did not start"
        time.sleep(0.2)
    try:
        yield url, root / "server.log"
    finally:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        log.close()


def _targets(api: httpx.Client) -> dict[str, list[str]]:
    """Request paths per endpoint, with real ids; submits the jobs and warms the tiles."""
    products = [p["id"] for p in api.get("/api/products").json()["items"]]
    pairs = [p["id"] for p in api.get("/api/pairs", params={"status": "all"}).json()["items"]]
    jobs = [api.post("/api/jobs", json={"left": products[0], "right": products[1],
                                        "left_window": WINDOW}).json()["id"]
            for _ in range(JOBS)]
    tiles = [f"/api/products/{p}/tiles/0/0/0.png" for p in products]
    for path in tiles:
        assert api.get(path).status_code == 200  # builds the pyramid once
    return {
        "GET /api/products": ["/api/products"],
        "GET /api/products/{id}": [f"/api/products/{p}" for p in products],
        "GET /api/pairs": ["/api/pairs?status=all"],
        "GET /api/pairs/{id}": [f"/api/pairs/{p}" for p in pairs],
        "GET /api/jobs": ["/api/jobs"],
        "GET /api/jobs/{id}": [f"/api/jobs/{j}" for j in jobs],
        "GET /api/products/{id}/tiles": [f"/api/products/{p}/tiles" for p in products],
        "GET .../tiles/{z}/{x}/{y}.png": tiles,
    }


def _client(url: str, targets: dict[str, list[str]], stop: float, seed: int, think_s: float,
            latencies: dict[str, list[float]], errors: list[str]) -> None:
    """One client: arrives within ``RAMP_S``, then on its own connection a request and a
    pause of mean ``think_s`` (0: none), until ``stop``. Latencies of requests started
    before the warm-up ends go under the name "warm-up"."""
    rng = random.Random(seed)
    names = sorted(targets)
    warm = stop - SECONDS + WARMUP_S
    time.sleep(rng.uniform(0, RAMP_S))
    with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN}"},
                      timeout=30) as client:
        while time.monotonic() < stop:
            name = rng.choice(names)
            key = name if time.monotonic() >= warm else "warm-up"
            started = time.perf_counter()
            try:
                answer = client.get(rng.choice(targets[name]))
                if answer.status_code != 200:
                    errors.append(f"{name}: HTTP {answer.status_code}")
            except httpx.HTTPError as exc:
                errors.append(f"{name}: {type(exc).__name__}")
            latencies[key].append((time.perf_counter() - started) * 1000)
            if think_s:
                time.sleep(rng.expovariate(1 / think_s))


def _watch_jobs(url: str, stop: float, seen: set[str]) -> None:
    """The job states during the run, once a second (to show a job was running)."""
    with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN}"},
                      timeout=30) as client:
        while time.monotonic() < stop:
            seen.update(job["state"] for job in client.get("/api/jobs").json()["items"])
            time.sleep(1.0)


def _load(url: str, targets: dict[str, list[str]], think_s: float) -> tuple[dict, list, set]:
    """Run the clients (threads: the async client of httpx could not keep 50 connections
    busy) and the job watcher for SECONDS; latencies per endpoint, errors, job states."""
    latencies: dict[str, list[float]] = defaultdict(list)
    errors: list[str] = []
    states: set[str] = set()
    stop = time.monotonic() + SECONDS
    threads = [threading.Thread(target=_watch_jobs, args=(url, stop, states))] + [
        threading.Thread(target=_client, args=(url, targets, stop, seed, think_s, latencies,
                                               errors)) for seed in range(CLIENTS)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return latencies, errors, states


def _percentile(values: list[float], fraction: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(fraction * len(ordered)))]


def _report(title: str, latencies: dict[str, list[float]], errors: list[str],
            states: set[str]) -> float:
    """Print the figures of one run; its p99 over every request after the warm-up (ms)."""
    warm_up = latencies.pop("warm-up", [])
    every = [ms for values in latencies.values() for ms in values]
    print(f"\n{title}: {CLIENTS} clients, {SECONDS:.0f} s ({WARMUP_S:.0f} s warm-up: "
          f"{len(warm_up)} requests, p99 {_percentile(warm_up or [0.0], 0.99):.0f} ms), "
          f"{len(every)} requests after it ({len(every) / (SECONDS - WARMUP_S):.0f}/s), "
          f"{len(errors)} errors, job states seen: "
          f"{', '.join(sorted(states))}; load average {os.getloadavg()[0]:.1f}")
    print(f"{'endpoint':34} {'requests':>8} {'p50 ms':>7} {'p95 ms':>7} {'p99 ms':>7}")
    rows = sorted(latencies.items()) + [("all", every)]
    for name, values in rows:
        print(f"{name:34} {len(values):8} {statistics.median(values):7.1f} "
              f"{_percentile(values, 0.95):7.1f} {_percentile(values, 0.99):7.1f}")
    return _percentile(every, 0.99)


def test_fifty_clients_for_thirty_seconds_while_a_job_runs(server):
    url, log = server
    with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN}"},
                      timeout=60) as api:
        targets = _targets(api)
        deadline = time.monotonic() + 120
        while "running" not in {j["state"] for j in api.get("/api/jobs").json()["items"]}:
            assert time.monotonic() < deadline, f"no job started: {log.read_text()[-2000:]}"
            time.sleep(0.2)
    latencies, errors, states = _load(url, targets, THINK_S)
    p99 = _report(f"users (think time {THINK_S} s)", latencies, errors, states)
    saturation = _load(url, targets, 0.0)
    _report("closed loop (no think time)", *saturation)
    assert "running" in states
    assert errors == [] and saturation[1] == [], (errors + saturation[1])[:10]
    assert p99 <= P99_LIMIT_MS
