"""The API under load keeps answering: held event streams and many tile clients take no
database connection from the other requests, the health check answers within a second
throughout, the busy routes say so (503 or 429 with Retry-After) instead of queueing
without end, and oversized bodies are refused at once. Against a real ``ohrc serve``
(uvicorn in its own process, on loopback) or uvicorn in a thread, with bounded clients."""

from __future__ import annotations

import asyncio
import gc
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import httpx
import pytest
import uvicorn
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy import select

from jobs_support import REPO_ROOT, WINDOW
from server.api.app import create_app
from server.catalog.browse import browse_folder
from server.catalog.ingest import ingest_paths
from server.core import slow_clients
from server.core.admission import UVICORN_OPTIONS, ServiceLimits
from server.core.db import make_engine, make_sessionmaker, upgrade_to_head
from server.core.models import Product
from server.core.settings import Settings, sqlite_url

STREAMS = 30
TILE_CLIENTS = 100
TILE_REQUESTS = 15
"""Requests each tile client sends (a bounded loop)."""
HEALTH_LIMIT_S = 1.0


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture(scope="module")
def catalogued(tmp_path_factory: pytest.TempPathFactory, tiny_archive: Path) -> Path:
    """A data directory cataloguing the tiny archive, browse pyramids built."""
    data_dir = tmp_path_factory.mktemp("load") / "data"
    data_dir.mkdir()
    url = sqlite_url(data_dir / "catalog.sqlite")
    upgrade_to_head(url)
    engine = make_engine(url)
    with make_sessionmaker(engine)() as session:
        assert not ingest_paths(
            session, [tiny_archive], [tiny_archive], browse_dir=browse_folder(data_dir)
        ).errors
    engine.dispose()
    return data_dir


@contextmanager
def ohrc_serve(data_dir: Path, archive: Path, **env: str) -> Iterator[tuple[str, subprocess.Popen]]:
    """``ohrc serve --no-worker`` in its own process on a free loopback port; its URL and
    process."""
    port = _free_port()
    environment = {
        **os.environ,
        "OHRC_DATA_DIR": str(data_dir),
        "OHRC_ARCHIVE_ROOTS": str(archive),
        "OHRC_DASK_WORKERS": "0",
        **env,
    }
    for name in ("DATABASE_URL", "OHRC_API_TOKEN", "OHRC_API_TOKEN_FILE"):
        environment.pop(name, None)
    log = (data_dir / f"serve-{port}.log").open("w")
    process = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--no-worker"],
        env=environment,
        cwd=REPO_ROOT,
        stdout=log,
        stderr=log,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"{url}/api/health", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert process.poll() is None and time.monotonic() < deadline, (
                data_dir / f"serve-{port}.log"
            ).read_text()[-3000:]
            time.sleep(0.2)
        yield url, process
    finally:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        log.close()


class HealthProbe(threading.Thread):
    """Probes /api/health every ``period`` s on its own connection until stopped; keeps
    each latency and every failure."""

    def __init__(self, url: str, period: float = 0.1) -> None:
        super().__init__(daemon=True)
        self.url, self.period = url, period
        self.latencies: list[float] = []
        self.failures: list[str] = []
        self.stop, self.probed = threading.Event(), threading.Event()

    def run(self) -> None:
        with httpx.Client(base_url=self.url, timeout=5) as client:
            while not self.stop.is_set():
                started = time.perf_counter()
                try:
                    answer = client.get("/api/health")
                    if answer.status_code != 200:
                        self.failures.append(f"HTTP {answer.status_code}")
                except httpx.HTTPError as exc:
                    self.failures.append(type(exc).__name__)
                self.latencies.append(time.perf_counter() - started)
                self.probed.set()
                self.stop.wait(self.period)

    def begin(self) -> HealthProbe:
        """Start probing; return once the first probe is in."""
        self.start()
        assert self.probed.wait(10), "the health check never answered"
        return self


def _judge(answer: httpx.Response, statuses: Counter, errors: list[str], what: str) -> None:
    """Count an answer: 200, a busy answer with Retry-After, or an error."""
    statuses[answer.status_code] += 1
    if answer.status_code == 200:
        return
    if answer.status_code in (429, 503) and answer.headers.get("retry-after"):
        return
    errors.append(f"{what}: HTTP {answer.status_code} {answer.text[:200]}")


async def _stream(
    url: str,
    job_id: str,
    opened: asyncio.Event,
    count: list[int],
    stop: asyncio.Event,
    statuses: Counter,
    errors: list[str],
) -> None:
    """One event stream held open until ``stop``."""
    async with httpx.AsyncClient(base_url=url, timeout=httpx.Timeout(30, read=60)) as client:
        async with client.stream("GET", f"/api/jobs/{job_id}/events") as stream:
            _judge(stream, statuses, errors, "events")
            if stream.status_code != 200:
                return
            lines = stream.aiter_lines()
            while not (await anext(lines)).startswith("event: job"):
                pass
            count[0] += 1
            if count[0] == STREAMS:
                opened.set()
            await stop.wait()


async def _tile_client(
    url: str, tiles: list[str], seed: int, statuses: Counter, errors: list[str]
) -> None:
    """TILE_REQUESTS random tiles with a random stretch (so that each one is rendered),
    one after the other; a busy answer is waited out as its Retry-After says (at most 1 s
    here, the load being bounded)."""
    rng = random.Random(seed)
    async with httpx.AsyncClient(base_url=url, timeout=30) as client:
        for _ in range(TILE_REQUESTS):
            low = rng.randint(0, 60)
            answer = await client.get(
                rng.choice(tiles), params={"low": low, "high": rng.randint(low + 100, 255)}
            )
            _judge(answer, statuses, errors, "tile")
            if answer.status_code == 503:
                await asyncio.sleep(min(1.0, float(answer.headers["retry-after"])) * rng.random())


async def _load(url: str, jobs: list[str], tiles: list[str]) -> tuple[Counter, Counter, list]:
    statuses_streams, statuses_tiles, errors = Counter(), Counter(), []
    opened, stop, count = asyncio.Event(), asyncio.Event(), [0]
    streams = [
        asyncio.create_task(
            _stream(url, jobs[n % len(jobs)], opened, count, stop, statuses_streams, errors)
        )
        for n in range(STREAMS)
    ]
    await asyncio.wait_for(opened.wait(), 60)  # 30 streams held open from here on
    async with httpx.AsyncClient(base_url=url, timeout=10) as api:
        assert (await api.get("/api/jobs")).status_code == 200  # the API still answers
    await asyncio.gather(
        *(_tile_client(url, tiles, seed, statuses_tiles, errors) for seed in range(TILE_CLIENTS))
    )
    async with httpx.AsyncClient(base_url=url, timeout=10) as api:
        assert (await api.get("/api/products")).status_code == 200
    stop.set()
    await asyncio.gather(*streams)
    return statuses_streams, statuses_tiles, errors


def test_streams_and_tile_clients_leave_the_health_check_answering(
    catalogued: Path, tiny_archive: Path
):
    """30 held event streams (each used to hold a pooled connection: after 15, every
    request waited for one) and 100 clients rendering tiles: the health check answers
    every probe within 1 s, nothing answers 500, the streams all open."""
    with ohrc_serve(catalogued, tiny_archive) as (url, _):
        with httpx.Client(base_url=url, timeout=30) as api:
            products = [p["id"] for p in api.get("/api/products").json()["items"]]
            jobs = [
                api.post(
                    "/api/jobs",
                    json={"left": products[0], "right": products[1], "left_window": WINDOW},
                ).json()["id"]
                for _ in range(5)
            ]  # queued: no worker, the streams stay open
            tiles = [
                f"/api/products/{p}/tiles/{z}/0/{y}.png"
                for p in products
                for z, y in ((0, 0), (1, 0), (1, 1))
            ]
        probe = HealthProbe(url).begin()
        try:
            streams, tile_statuses, errors = asyncio.run(_load(url, jobs, tiles))
        finally:
            probe.stop.set()
            probe.join()
    print(
        f"\nstreams {dict(streams)}, tiles {dict(tile_statuses)}; health: "
        f"{len(probe.latencies)} probes, max {max(probe.latencies) * 1000:.0f} ms"
    )
    assert errors == [], errors[:5]
    assert streams == {200: STREAMS}
    assert sum(tile_statuses.values()) == TILE_CLIENTS * TILE_REQUESTS
    assert tile_statuses[200] > 0
    assert probe.failures == [] and len(probe.latencies) > 20
    assert max(probe.latencies) < HEALTH_LIMIT_S


def test_oversized_bodies_are_refused_at_once_and_health_keeps_answering(
    catalogued: Path, tiny_archive: Path
):
    """Bodies announcing 50 MB get 413 before the server reads any of them, chunked bodies
    as soon as they pass the route's limit (64 kB), while the health check answers."""
    with ohrc_serve(catalogued, tiny_archive) as (url, _):
        port = int(url.rsplit(":", 1)[1])
        probe = HealthProbe(url, 0.05).begin()
        answers: list[tuple[str, float]] = []

        def oversized(chunked: bool) -> None:
            try:
                _oversized(chunked)
            except OSError as exc:
                answers.append((repr(exc), 0.0))

        def _oversized(chunked: bool) -> None:
            with socket.create_connection(("127.0.0.1", port), timeout=5) as connection:
                length = "Transfer-Encoding: chunked" if chunked else "Content-Length: 50000000"
                started = time.monotonic()
                connection.sendall(
                    f"POST /api/ingest HTTP/1.1\r\nHost: x\r\nContent-Type: "
                    f"application/json\r\n{length}\r\n\r\n".encode()
                )
                piece = b"[" * 4096
                for _ in range(17 if chunked else 0):  # chunks past the 64 kB limit
                    connection.sendall(f"{len(piece):x}\r\n".encode() + piece + b"\r\n")
                head = connection.recv(200).decode("latin-1")  # and never the rest
                answers.append((head.split("\r\n", 1)[0], time.monotonic() - started))

        try:
            threads = [threading.Thread(target=oversized, args=(n % 2 == 1,)) for n in range(20)]
            for thread in threads:
                thread.start()
            for thread in threads:
                thread.join(30)
            time.sleep(0.5)
        finally:
            probe.stop.set()
            probe.join()
    assert len(answers) == 20
    assert {status for status, _ in answers} == {"HTTP/1.1 413 Request Entity Too Large"}
    assert max(seconds for _, seconds in answers) < 2.0
    assert probe.failures == [] and max(probe.latencies) < HEALTH_LIMIT_S


# --- the limits themselves, on uvicorn in a thread --------------------------------------


@contextmanager
def live(app: FastAPI, **options: object) -> Iterator[str]:
    """The app served by uvicorn (with ``options``) on a free loopback port in a thread;
    its base URL."""
    port = _free_port()
    config = uvicorn.Config(app, host="127.0.0.1", port=port, log_level="error", **options)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        assert time.monotonic() < deadline and thread.is_alive(), "uvicorn did not start"
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(10)


@pytest.fixture
def load_settings(tmp_path: Path, catalogued: Path, tiny_archive: Path) -> Settings:
    """Settings on a copy of the catalogued data directory."""
    import shutil

    data_dir = Path(shutil.copytree(catalogued, tmp_path / "data"))
    return Settings(
        data_dir=data_dir,
        database_url=sqlite_url(data_dir / "catalog.sqlite"),
        archive_roots=(tiny_archive,),
    )


def _queued_job(url: str) -> str:
    with httpx.Client(base_url=url, timeout=10) as api:
        products = [p["id"] for p in api.get("/api/products").json()["items"]]
        return api.post(
            "/api/jobs", json={"left": products[0], "right": products[1], "left_window": WINDOW}
        ).json()["id"]


def test_event_streams_are_capped_per_client_and_in_all(load_settings: Settings):
    limits = replace(ServiceLimits(), max_streams_per_client=3, max_streams=5)
    with live(create_app(replace(load_settings, service=limits))) as url:
        job = _queued_job(url)

        async def open_streams() -> list[tuple[str, int, str | None]]:
            held, answers = [], []
            for source in ["127.0.0.1"] * 4 + ["127.0.0.2"] * 3:
                client = httpx.AsyncClient(
                    base_url=url,
                    timeout=10,
                    transport=(httpx.AsyncHTTPTransport(local_address=source)),
                )
                stream = await client.send(
                    client.build_request("GET", f"/api/jobs/{job}/events"), stream=True
                )
                answers.append((source, stream.status_code, stream.headers.get("retry-after")))
                held.append((client, stream))
            for client, stream in held:
                await stream.aclose()
                await client.aclose()
            return answers

        answers = asyncio.run(open_streams())
        with httpx.Client(base_url=url, timeout=10) as api:  # the slots came free again
            with api.stream("GET", f"/api/jobs/{job}/events") as stream:
                assert stream.status_code == 200
    assert [status for _, status, _ in answers] == [200, 200, 200, 429, 200, 200, 503]
    assert all(retry for _, status, retry in answers if status != 200)


def _slow_renders(monkeypatch: pytest.MonkeyPatch, seconds: float) -> None:
    """Every image tile rendered takes ``seconds`` longer; the tiles kept by the process
    (``server.api.http_cache.KEPT``, shared by every app in it: earlier tests rendered
    these tiles) are let go, so that each tile asked is rendered."""
    import server.api.routers.tiles as tile_routes
    from server.api.http_cache import KEPT

    KEPT.clear()

    render = tile_routes.tile_png
    monkeypatch.setattr(
        tile_routes, "tile_png", lambda *args: (time.sleep(seconds), render(*args))[1]
    )


def _at_once(url: str, paths: list[str]) -> list[tuple[int, str | None, float]]:
    """GET every path at the same moment, each on a client opened beforehand (opening one
    costs tenths of a second on a busy machine); (status, Retry-After, seconds) each."""
    clients = [httpx.Client(base_url=url, timeout=30) for _ in paths]
    start = threading.Barrier(len(paths))
    results: list = [None] * len(paths)

    def fetch(n: int) -> None:
        start.wait()
        started = time.monotonic()
        answer = clients[n].get(paths[n])
        results[n] = (
            answer.status_code,
            answer.headers.get("retry-after"),
            time.monotonic() - started,
        )

    threads = [threading.Thread(target=fetch, args=(n,)) for n in range(len(paths))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for client in clients:
        client.close()
    return results


def test_tiles_beyond_the_rendering_slots_are_answered_503_at_once(
    load_settings: Settings, monkeypatch: pytest.MonkeyPatch
):
    """The refusals come while the first render still runs: measured against the first
    answer rendered, not against the clock, so a pause of the whole process (a garbage
    collection of a long test session, a busy machine) delays both alike."""
    _slow_renders(monkeypatch, 1.5)
    limits = replace(ServiceLimits(), tile_concurrency=1, tile_queue=1)
    with live(create_app(replace(load_settings, service=limits))) as url:
        with httpx.Client(base_url=url) as api:
            product = api.get("/api/products").json()["items"][0]["id"]
        tiles = [f"/api/products/{product}/tiles/0/0/0.png?low={n}&high=200" for n in range(6)]
        gc.collect()
        results = _at_once(url, tiles)
        assert httpx.get(f"{url}/api/health").status_code == 200
    statuses = Counter(status for status, _, _ in results)
    assert statuses == {200: 2, 503: 4}, results  # one rendering, one waiting, 4 refused
    first_rendered = min(seconds for status, _, seconds in results if status == 200)
    refused = [(retry, seconds) for status, retry, seconds in results if status == 503]
    assert all(retry == "1" for retry, _ in refused), refused
    assert all(seconds < first_rendered - 1.0 for _, seconds in refused), results


def test_a_rendered_tile_is_answered_while_every_rendering_slot_is_taken(
    load_settings: Settings, monkeypatch: pytest.MonkeyPatch
):
    """A tile already rendered (kept, or the client's own copy: 304) needs no rendering
    slot: it is answered at once while slow renders hold the only slot and wait for it
    (the queue not full: then tiles are shed at the door). "At once": before the first
    render is done, half its time ahead (a pause of the whole process delays both)."""
    _slow_renders(monkeypatch, 1.5)
    limits = replace(ServiceLimits(), tile_concurrency=1, tile_queue=2)
    with live(create_app(replace(load_settings, service=limits))) as url:
        with httpx.Client(base_url=url) as api:
            product = api.get("/api/products").json()["items"][0]["id"]
            kept = f"/api/products/{product}/tiles/0/0/0.png"
            etag = api.get(kept).headers["etag"]  # rendered once, then kept
        renders = [f"{kept}?low={n}&high=200" for n in range(2)]
        with httpx.Client(base_url=url, timeout=30) as viewer:
            answers: list[tuple[int, float]] = []
            threads = [
                threading.Thread(
                    target=lambda p=p: answers.append((viewer.get(p).status_code, time.monotonic()))
                )
                for p in renders
            ]
            gc.collect()
            for thread in threads:
                thread.start()
            time.sleep(0.3)  # both renders admitted: one rendering, one waiting
            again = viewer.get(kept)
            revalidated = viewer.get(kept, headers={"If-None-Match": etag})
            answered = time.monotonic()
            for thread in threads:
                thread.join()
    assert again.status_code == 200 and revalidated.status_code == 304
    assert sorted(status for status, _ in answers) == [200, 200]
    first_rendered = min(done for _, done in answers)
    assert answered < first_rendered - 0.75, (answered, answers)


def test_a_free_rendering_slot_goes_to_the_waiting_clients_in_turn():
    """Client A's burst of three waits behind client B's single request: slots are handed
    out round robin by client, first come first served within one."""
    from server.core.admission import Slots

    async def run() -> list[str]:
        slots = Slots("tile rendering", 1, 8, wait_s=5.0)
        served: list[str] = []
        assert await slots.enter("held")

        async def ask(client: str, n: int) -> None:
            assert await slots.enter(client)
            served.append(f"{client}{n}")
            await asyncio.sleep(0.01)
            slots.leave()

        tasks = [asyncio.create_task(ask("A", n)) for n in range(3)]
        await asyncio.sleep(0.01)
        tasks.append(asyncio.create_task(ask("B", 0)))
        await asyncio.sleep(0.01)
        slots.leave()  # the held slot comes free
        await asyncio.gather(*tasks)
        assert slots.busy == slots.waiting == 0
        return served

    assert asyncio.run(run()) == ["A0", "B0", "A1", "A2"]


def test_a_waiting_render_that_times_out_or_leaves_gives_its_place_back():
    from server.core.admission import Slots

    async def run() -> None:
        slots = Slots("tile rendering", 1, 1, wait_s=0.05)
        assert await slots.enter("a")
        assert not await slots.enter("b")  # waited 0.05 s, none came
        assert slots.waiting == 0 and slots.refused == 1
        waiting = asyncio.create_task(slots.enter("c"))
        await asyncio.sleep(0.01)
        waiting.cancel()  # the client left
        with pytest.raises(asyncio.CancelledError):
            await waiting
        assert slots.waiting == 0
        slots.leave()
        assert slots.busy == 0

    asyncio.run(run())


def test_health_needs_no_pooled_connection_and_a_request_waiting_too_long_is_503(
    load_settings: Settings,
):
    """Every connection of the request pool taken (here its only one): the health check
    still answers, with the product count; other requests wait the pool timeout and get
    503 with Retry-After."""
    limits = replace(ServiceLimits(), db_pool_size=1, db_pool_timeout_s=0.3)
    app = create_app(replace(load_settings, service=limits))
    with TestClient(app) as client:
        with app.state.sessionmaker() as held:
            held.scalar(select(Product.id).limit(1))  # checks out the pool's connection
            started = time.monotonic()
            health = client.get("/api/health")
            assert health.status_code == 200 and time.monotonic() - started < 0.5
            assert health.json()["products"] == 3 and health.json()["database"] == "ok"
            busy = client.get("/api/products")
            assert busy.status_code == 503 and busy.headers["retry-after"] == "1"
        assert client.get("/api/products").status_code == 200


def test_a_stream_holds_no_connection_of_the_request_pool(load_settings: Settings):
    """With a pool of one connection, three streams stay open and requests still get it."""
    limits = replace(ServiceLimits(), db_pool_size=1, db_pool_timeout_s=2)
    with live(create_app(replace(load_settings, service=limits))) as url:
        job = _queued_job(url)
        with (
            httpx.Client(base_url=url, timeout=10) as first,
            httpx.Client(base_url=url, timeout=10) as second,
            httpx.Client(base_url=url, timeout=10) as third,
            httpx.Client(base_url=url, timeout=5) as api,
        ):
            held = [
                client.send(client.build_request("GET", f"/api/jobs/{job}/events"), stream=True)
                for client in (first, second, third)
            ]
            assert [stream.status_code for stream in held] == [200, 200, 200]
            for _ in range(5):
                assert api.get(f"/api/jobs/{job}").status_code == 200
            for stream in held:
                stream.close()


def test_serve_stops_within_seconds_with_streams_open_and_closes_idle_connections(
    catalogued: Path, tiny_archive: Path
):
    """uvicorn waits for open connections at shutdown: an event stream used to keep
    ``ohrc serve`` running after SIGTERM until killed. Idle keep-alive connections are
    closed after 5 s; a request whose path and headers pass 16 kB is refused (431)."""
    with ohrc_serve(catalogued, tiny_archive) as (url, process):
        job = _queued_job(url)
        port = int(url.rsplit(":", 1)[1])
        with socket.create_connection(("127.0.0.1", port), timeout=10) as idle:
            idle.sendall(b"GET /api/health HTTP/1.1\r\nHost: x\r\n\r\n")
            assert idle.recv(100).startswith(b"HTTP/1.1 200")
            started = time.monotonic()
            while idle.recv(4096):  # the rest of the answer, then the server's close
                pass
            assert 4 < time.monotonic() - started < 8
        big = httpx.get(f"{url}/api/health", headers={"X-Padding": "p" * 20_000})
        assert big.status_code == 431
        stream = httpx.Client(base_url=url, timeout=30)
        held = stream.send(stream.build_request("GET", f"/api/jobs/{job}/events"), stream=True)
        assert held.status_code == 200
        started = time.monotonic()
        process.send_signal(signal.SIGTERM)
        while process.poll() is None:
            assert time.monotonic() - started < 10, "ohrc serve did not stop"
            time.sleep(0.1)
        stopped = time.monotonic() - started
        stream.close()
    assert stopped < 9


def test_renders_waiting_must_leave_request_threads_free():
    from server.core.admission import AdmissionError

    assert ServiceLimits.from_env({"OHRC_TILE_QUEUE": "31"}).tile_queue == 31
    with pytest.raises(AdmissionError, match="OHRC_TILE_QUEUE .32. must be less than"):
        ServiceLimits.from_env({"OHRC_TILE_QUEUE": "32"})


# --- slow clients ------------------------------------------------------------------------


def _raw(url: str) -> socket.socket:
    host, port = url.removeprefix("http://").split(":")
    connection = socket.create_connection((host, int(port)), timeout=10)
    return connection


def _until_closed(connection: socket.socket) -> tuple[bytes, float]:
    """Everything the server sends until it closes the connection, and how long it took."""
    started, received = time.monotonic(), b""
    while chunk := connection.recv(4096):
        received += chunk
    return received, time.monotonic() - started


def test_slow_heads_and_paused_bodies_are_cut_off(
    load_settings: Settings, monkeypatch: pytest.MonkeyPatch
):
    """The options ``ohrc serve`` runs uvicorn with, the timeouts cut to 1 s: a connection
    that sends nothing, and one that trickles its headers, get 408 and are closed; a body
    that pauses is closed; a request sent in time is answered."""
    monkeypatch.setattr(slow_clients, "HEAD_TIMEOUT_S", 1.0)
    monkeypatch.setattr(slow_clients, "BODY_IDLE_S", 1.0)
    with live(create_app(load_settings), **UVICORN_OPTIONS) as url:
        silent = _raw(url)
        answer, seconds = _until_closed(silent)
        assert answer.startswith(b"HTTP/1.1 408 ") and 0.8 < seconds < 3

        trickle = _raw(url)
        trickle.sendall(b"GET /api/health HTTP/1.1\r\nHost: x\r\n")
        started, answer = time.monotonic(), b""
        trickle.settimeout(0.2)
        for n in range(30):  # a header line every 0.2 s until the server answers
            try:
                answer = trickle.recv(4096)
                break
            except TimeoutError:
                trickle.sendall(f"X-Slow-{n}: 1\r\n".encode())
        assert 0.8 < time.monotonic() - started < 3 and answer.startswith(b"HTTP/1.1 408 ")

        paused = _raw(url)
        paused.sendall(
            b"POST /api/jobs/estimate HTTP/1.1\r\nHost: x\r\ncontent-type: application/json"
            b'\r\ncontent-length: 200\r\n\r\n{"left_window": '
        )
        answer, seconds = _until_closed(paused)
        assert answer == b"" and 0.8 < seconds < 3

        assert httpx.get(f"{url}/api/health", timeout=5).status_code == 200
        assert UVICORN_OPTIONS["http"] is slow_clients.TimedHttpProtocol
