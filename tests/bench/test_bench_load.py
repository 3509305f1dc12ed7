"""Benchmark: 50 concurrent clients for 30 s against a real ``ohrc serve`` (uvicorn in its
own process, on loopback, an access token configured) while its embedded worker runs
stereo jobs on the tiny archive. Each client (a thread, one HTTP connection of its own)
picks one of the product, pair, job and tile endpoints at random, waits for the answer,
then pauses a random think time (exponential, mean ``THINK_S``: a scientist's browser
panning a viewer and reading a table). The clients arrive over the first ``RAMP_S``; the
requests started in the first ``WARMUP_S`` (new connections, the server's thread pool
growing) are reported apart and left out of the figures, as load tools do. Beside them,
throughout that run: ``STREAMS`` clients holding job event streams (reopened when their
job ends), ``TILE_CLIENTS`` image viewers fetching bursts of ``TILE_BURST`` tiles, half of
them with a random stretch of their own (rendered for them), and pausing ``TILE_THINK_S``
on average, and a health probe every 0.1 s; the viewers and streams, and the probe, run
in processes of their own. Targets: no error from any of them (a tile a viewer is
answered 503 with Retry-After, the server shedding load, is counted apart and waited
out; one sent on a kept-alive connection the server closed after its 5 idle seconds is
sent again once, as a browser does, and counted apart too), API p99 at most 200 ms, every
health probe within 1 s. A second run without pauses and without the others (a closed
loop, the most 50 clients can ask) gives the saturation throughput. Run with `make bench`
(or `pytest -s tests/bench/test_bench_load.py`); the figures are printed.
"""

from __future__ import annotations

import asyncio
import multiprocessing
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
STREAMS = 30
STREAM_JOBS = 6
TILE_CLIENTS = 100
TILE_BURST = 4
TILE_THINK_S = 10.0
RESTRETCH = 0.5
"""Share of a viewer's tiles asked with a stretch of its own (rendered for it); the others
have the default stretch (rendered once, then served from the server's kept tiles)."""
HEALTH_LIMIT_S = 1.0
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
    env = {
        **os.environ,
        "OHRC_API_TOKEN": TOKEN,
        "OHRC_ARCHIVE_ROOTS": str(archive),
        "OHRC_DATA_DIR": str(data),
        "OHRC_DASK_WORKERS": "0",
    }
    env.pop("DATABASE_URL", None)
    cli = [sys.executable, "-m", "server.cli"]
    subprocess.run(
        [*cli, "ingest", str(archive)],
        env=env,
        cwd=REPO_ROOT,
        check=True,
        stdout=subprocess.DEVNULL,
    )
    port = _free_port()
    log = (root / "server.log").open("w")
    process = subprocess.Popen(
        [*cli, "serve", "--port", str(port)], env=env, cwd=REPO_ROOT, stdout=log, stderr=log
    )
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
    jobs = [
        api.post(
            "/api/jobs", json={"left": products[0], "right": products[1], "left_window": WINDOW}
        ).json()["id"]
        for _ in range(JOBS)
    ]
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


def _client(
    url: str,
    targets: dict[str, list[str]],
    stop: float,
    seed: int,
    think_s: float,
    latencies: dict[str, list[float]],
    errors: list[str],
) -> None:
    """One client: arrives within ``RAMP_S``, then on its own connection a request and a
    pause of mean ``think_s`` (0: none), until ``stop``. Latencies of requests started
    before the warm-up ends go under the name "warm-up"."""
    rng = random.Random(seed)
    names = sorted(targets)
    warm = stop - SECONDS + WARMUP_S
    time.sleep(rng.uniform(0, RAMP_S))
    with httpx.Client(
        base_url=url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=30
    ) as client:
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
    with httpx.Client(
        base_url=url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=30
    ) as client:
        while time.monotonic() < stop:
            seen.update(job["state"] for job in client.get("/api/jobs").json()["items"])
            time.sleep(1.0)


def _load(
    url: str, targets: dict[str, list[str]], think_s: float, others: Others | None = None
) -> tuple[dict, list, set]:
    """Run the clients (threads: the async client of httpx could not keep 50 connections
    busy) and the job watcher for SECONDS, and ``others`` (streams, viewers, the health
    probe) beside them; latencies per endpoint, errors, job states."""
    latencies: dict[str, list[float]] = defaultdict(list)
    errors: list[str] = []
    states: set[str] = set()
    stop = time.monotonic() + SECONDS  # CLOCK_MONOTONIC: the same in every process
    processes = (
        [] if others is None else [others.start(url, stop, part) for part in ("health", "viewers")]
    )
    threads = [threading.Thread(target=_watch_jobs, args=(url, stop, states))] + [
        threading.Thread(
            target=_client, args=(url, targets, stop, seed, think_s, latencies, errors)
        )
        for seed in range(CLIENTS)
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    if others is not None:
        for process, pipe in processes:
            others.collect(pipe.recv())
            process.join()
    return latencies, errors, states


class Others:
    """The event streams, the image viewers and the health probe run beside the clients,
    and what they saw."""

    def __init__(self, jobs: list[str], tiles: list[str]) -> None:
        self.jobs, self.tiles = jobs, tiles
        self.errors: list[str] = []
        self.health_ms: list[float] = []
        self.streams_opened = self.events = self.tiles_served = self.tiles_shed = 0
        self.tiles_retried = 0
        self.tile_ms: list[float] = []
        self.most_streams = self._open = 0

    def start(self, url: str, stop: float, part: str):  # noqa: ANN201
        """Run ``part`` ("health": the probe; "viewers": the streams and the viewers) in a
        process of its own, so that no client waits for another's Python lock; (process,
        the pipe its figures come back through)."""
        context = multiprocessing.get_context("fork")
        receiver, sender = context.Pipe(duplex=False)
        process = context.Process(target=self._part, args=(url, stop, part, sender), daemon=True)
        process.start()
        sender.close()
        return process, receiver

    def _part(self, url: str, stop: float, part: str, pipe) -> None:  # noqa: ANN001
        if part == "health":
            self.health(url, stop)
        else:
            asyncio.run(self.run(url, stop))
        pipe.send(vars(self))
        pipe.close()

    def collect(self, seen: dict) -> None:
        """Add what a part's process saw."""
        for name, value in seen.items():
            if name in ("jobs", "tiles", "_open"):
                continue
            if isinstance(value, list):
                getattr(self, name).extend(value)
            else:
                setattr(
                    self,
                    name,
                    getattr(self, name) + value
                    if name != "most_streams"
                    else max(getattr(self, name), value),
                )

    def health(self, url: str, stop: float) -> None:
        """Probe /api/health every 0.1 s on a connection of its own (no token: it needs
        none)."""
        with httpx.Client(base_url=url, timeout=5) as client:
            while time.monotonic() < stop:
                started = time.perf_counter()
                try:
                    answer = client.get("/api/health")
                    if answer.status_code != 200:
                        self.errors.append(f"health: HTTP {answer.status_code}")
                except httpx.HTTPError as exc:
                    self.errors.append(f"health: {type(exc).__name__}")
                self.health_ms.append((time.perf_counter() - started) * 1000)
                time.sleep(0.1)

    async def run(self, url: str, stop: float) -> None:
        headers = {"Authorization": f"Bearer {TOKEN}"}
        async with httpx.AsyncClient(
            base_url=url, headers=headers, timeout=30, limits=httpx.Limits(max_connections=None)
        ) as client:
            await asyncio.gather(
                *(self._stream(client, stop, n) for n in range(STREAMS)),
                *(self._viewer(client, stop, n) for n in range(TILE_CLIENTS)),
            )

    async def _stream(self, client: httpx.AsyncClient, stop: float, seed: int) -> None:
        """A job's event stream, read until its end; then (after 1 s) another one's."""
        rng = random.Random(1000 + seed)
        await asyncio.sleep(rng.uniform(0, RAMP_S))
        while time.monotonic() < stop:
            job = rng.choice(self.jobs)
            try:
                async with client.stream(
                    "GET", f"/api/jobs/{job}/events", timeout=httpx.Timeout(30, read=20)
                ) as stream:
                    if stream.status_code != 200:
                        self.errors.append(f"events: HTTP {stream.status_code}")
                        await asyncio.sleep(1.0)
                        continue
                    self.streams_opened += 1
                    self._open += 1
                    self.most_streams = max(self.most_streams, self._open)
                    try:
                        async for line in stream.aiter_lines():
                            if line.startswith("event: job"):
                                self.events += 1
                            if line.startswith("event: end") or time.monotonic() >= stop:
                                break
                    finally:
                        self._open -= 1
            except httpx.HTTPError as exc:
                self.errors.append(f"events: {type(exc).__name__}")
            await asyncio.sleep(1.0)

    async def _viewer(self, client: httpx.AsyncClient, stop: float, seed: int) -> None:
        """Bursts of TILE_BURST tiles with a random stretch, TILE_THINK_S apart on average;
        a 503 with Retry-After is waited out, a request on a connection the server closed
        (idle past its keep-alive) is sent again once."""
        rng = random.Random(2000 + seed)
        await asyncio.sleep(rng.uniform(0, RAMP_S))
        while time.monotonic() < stop:
            for _ in range(TILE_BURST):
                low = rng.randint(0, 60)
                stretch = {"low": low, "high": rng.randint(low + 100, 255)}
                path = rng.choice(self.tiles)
                params = stretch if rng.random() < RESTRETCH else None
                started = time.perf_counter()
                try:
                    try:
                        answer = await client.get(path, params=params)
                    except (httpx.ReadError, httpx.RemoteProtocolError):
                        # a kept-alive connection the server closed as it was reused (idle
                        # 5 s): retried once on a new one, as browsers do
                        self.tiles_retried += 1
                        answer = await client.get(path, params=params)
                except httpx.HTTPError as exc:
                    self.errors.append(f"tile: {type(exc).__name__}")
                    continue
                if answer.status_code == 200:
                    self.tiles_served += 1
                    self.tile_ms.append((time.perf_counter() - started) * 1000)
                elif answer.status_code == 503 and answer.headers.get("retry-after"):
                    self.tiles_shed += 1
                    await asyncio.sleep(float(answer.headers["retry-after"]))
                else:
                    self.errors.append(f"tile: HTTP {answer.status_code}")
            await asyncio.sleep(rng.expovariate(1 / TILE_THINK_S))

    def report(self) -> None:
        print(
            f"beside them: {STREAMS} event streams ({self.streams_opened} opened, at most "
            f"{self.most_streams} at once, {self.events} job events), {TILE_CLIENTS} "
            f"viewers ({self.tiles_served} tiles served, p99 "
            f"{_percentile(self.tile_ms or [0.0], 0.99):.0f} ms, {self.tiles_shed} shed "
            f"with 503 + Retry-After, {self.tiles_retried} retried on a new connection), "
            f"health: {len(self.health_ms)} probes, p99 "
            f"{_percentile(self.health_ms or [0.0], 0.99):.0f} ms, max "
            f"{max(self.health_ms or [0.0]):.0f} ms; {len(self.errors)} errors"
        )


def _percentile(values: list[float], fraction: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(fraction * len(ordered)))]


def _report(
    title: str, latencies: dict[str, list[float]], errors: list[str], states: set[str]
) -> float:
    """Print the figures of one run; its p99 over every request after the warm-up (ms)."""
    warm_up = latencies.pop("warm-up", [])
    every = [ms for values in latencies.values() for ms in values]
    print(
        f"\n{title}: {CLIENTS} clients, {SECONDS:.0f} s ({WARMUP_S:.0f} s warm-up: "
        f"{len(warm_up)} requests, p99 {_percentile(warm_up or [0.0], 0.99):.0f} ms), "
        f"{len(every)} requests after it ({len(every) / (SECONDS - WARMUP_S):.0f}/s), "
        f"{len(errors)} errors, job states seen: "
        f"{', '.join(sorted(states))}; load average {os.getloadavg()[0]:.1f}"
    )
    print(f"{'endpoint':34} {'requests':>8} {'p50 ms':>7} {'p95 ms':>7} {'p99 ms':>7}")
    rows = sorted(latencies.items()) + [("all", every)]
    for name, values in rows:
        print(
            f"{name:34} {len(values):8} {statistics.median(values):7.1f} "
            f"{_percentile(values, 0.95):7.1f} {_percentile(values, 0.99):7.1f}"
        )
    return _percentile(every, 0.99)


def test_fifty_clients_for_thirty_seconds_while_a_job_runs(server):
    url, log = server
    with httpx.Client(
        base_url=url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=60
    ) as api:
        targets = _targets(api)
        products = [p["id"] for p in api.get("/api/products").json()["items"]]
        streamed = [
            api.post(
                "/api/jobs", json={"left": products[0], "right": products[1], "left_window": WINDOW}
            ).json()["id"]
            for _ in range(STREAM_JOBS)
        ]  # queued behind the others: streams stay open
        deadline = time.monotonic() + 120
        while "running" not in {j["state"] for j in api.get("/api/jobs").json()["items"]}:
            assert time.monotonic() < deadline, f"no job started: {log.read_text()[-2000:]}"
            time.sleep(0.2)
    tiles = [
        f"{path.rsplit('/', 3)[0]}/{z}/0/{y}.png"
        for path in targets["GET .../tiles/{z}/{x}/{y}.png"]
        for z, y in ((0, 0), (1, 0), (1, 1))
    ]
    others = Others(streamed, tiles)
    latencies, errors, states = _load(url, targets, THINK_S, others)
    p99 = _report(f"users (think time {THINK_S} s)", latencies, errors, states)
    others.report()
    saturation = _load(url, targets, 0.0)
    _report("closed loop (no think time)", *saturation)
    assert "running" in states
    assert errors == [] and saturation[1] == [], (errors + saturation[1])[:10]
    assert others.errors == [], others.errors[:10]
    assert others.most_streams >= STREAMS - 3
    assert p99 <= P99_LIMIT_MS
    assert len(others.health_ms) > 100 and max(others.health_ms) <= HEALTH_LIMIT_S * 1000
