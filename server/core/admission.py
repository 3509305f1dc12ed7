"""Admission control: what the API serves at once, and the threads and connections behind it.

- Request threads: the synchronous routes run in a pool of ``api_threads`` threads
  (``OHRC_API_THREADS``, default 32); each holds at most one database connection, and only
  while its route runs (``server.db.SessionDep`` closes the session before the answer is
  sent, so a long download holds none). The request pool has ``api_threads + 4``
  connections (``OHRC_DB_POOL_SIZE``) and a request that waits ``db_pool_timeout_s``
  (``OHRC_DB_POOL_TIMEOUT_S``, 10 s) for one is answered 503 with ``Retry-After``.
- Rendering: a tile (image or DEM) already rendered is answered from the kept tiles
  (``server.api.http_cache``) or with 304 at once; only a tile to render takes one of
  ``tile_concurrency`` rendering slots (``OHRC_TILE_CONCURRENCY``, default half the cores,
  at least one: the rest of the API keeps its share of the machine), as does a product's
  pyramid built at its first tile. At most ``tile_queue`` more (``OHRC_TILE_QUEUE``, 16,
  fewer than the request threads: a waiting render holds its thread) wait up to ``WAIT_S``
  for a slot, which goes to the waiting clients in turn (round robin by address, so one
  viewer's burst does not hold back another client's tile); the rest are answered 503 with
  ``Retry-After`` at once. Before it takes a thread, a tile request passes one of
  ``DOORS_PER_SLOT`` doors per rendering slot (quick work: finding the tile, answering it
  kept; ``DOOR_QUEUE`` more wait on the event loop up to ``DOOR_WAIT_S``, round robin
  too), so that few threads compete with the event loop at once. The other heavy routes
  (propose-window, the overlap, an image position on the ground, profiles, legends, the
  3D view, a pair rebuild) share a second limit of the same size, taken before the route
  runs (waiting without a thread); ingest runs one request at a time.
- Event streams (``GET /api/jobs/{id}/events``): at most ``max_streams_per_client`` per
  client address (``OHRC_MAX_STREAMS_PER_CLIENT``, 32: answered 429) and ``max_streams`` in
  all (``OHRC_MAX_STREAMS``, 256: answered 503), with ``Retry-After``. A stream holds no
  thread and no connection (``server.jobs.broadcast``).
- ``GET /api/health`` reads nothing from the request pool (``server.api.monitor``).
- The interpreter lock changes hands every millisecond (``SWITCH_INTERVAL_S``), not every 5.
"""

from __future__ import annotations

import os
import re
import sys
from collections import Counter, OrderedDict, deque
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import anyio
from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import JSONResponse
from sqlalchemy.exc import TimeoutError as PoolTimeoutError
from starlette.types import ASGIApp, Receive, Scope, Send

from server.core.slow_clients import TimedHttpProtocol

WAIT_S = 2.0
"""Longest a request waits for a rendering slot."""
DOORS_PER_SLOT = 8
"""Tile requests in a request thread at once, finding their tile or answering a kept one
(not counting those waiting for a rendering slot or rendering), per rendering slot."""
DOOR_QUEUE = 256
DOOR_WAIT_S = 5.0
"""Tile requests waiting for a door (on the event loop, without a thread), and for how
long at most: longer than a render's wait, the doors' work being short."""
_DOOR = "ohrc.tile_door"
STREAM_RETRY_S = 10
BUSY_RETRY_S = 1


class AdmissionError(ValueError):
    """An admission setting holds a value the application cannot use."""


def _half_the_cores() -> int:
    cores = (
        len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 2)
    )
    return max(1, cores // 2)


@dataclass(frozen=True)
class ServiceLimits:
    """How much the API serves at once (see the module doc)."""

    api_threads: int = 32
    db_pool_size: int | None = None
    db_pool_timeout_s: float = 10.0
    tile_concurrency: int = field(default_factory=_half_the_cores)
    tile_queue: int = 16
    max_streams: int = 256
    max_streams_per_client: int = 32

    @classmethod
    def from_env(cls, env: Mapping[str, str]) -> ServiceLimits:
        """The limits of ``OHRC_API_THREADS``, ``OHRC_DB_POOL_SIZE``,
        ``OHRC_DB_POOL_TIMEOUT_S``, ``OHRC_TILE_CONCURRENCY``, ``OHRC_TILE_QUEUE``,
        ``OHRC_MAX_STREAMS`` and ``OHRC_MAX_STREAMS_PER_CLIENT``."""
        default = cls()

        def given(name: str, low: int = 1) -> int | None:
            text = env.get(name, "").strip()
            if not text:
                return None
            if not text.isdigit() or int(text) < low:
                raise AdmissionError(
                    f"{name} must be a whole number of at least {low}, got {text!r}"
                )
            return int(text)

        def whole(name: str, value: int, low: int = 1) -> int:
            found = given(name, low)
            return value if found is None else found

        timeout = env.get("OHRC_DB_POOL_TIMEOUT_S", "").strip()
        try:
            timeout_s = float(timeout) if timeout else default.db_pool_timeout_s
        except ValueError:
            timeout_s = -1.0
        if not 0 < timeout_s < 3600:
            raise AdmissionError(
                f"OHRC_DB_POOL_TIMEOUT_S must be seconds (0 to 3600), got {timeout!r}"
            )
        limits = cls(
            api_threads=whole("OHRC_API_THREADS", default.api_threads),
            db_pool_size=given("OHRC_DB_POOL_SIZE"),
            db_pool_timeout_s=timeout_s,
            tile_concurrency=whole("OHRC_TILE_CONCURRENCY", default.tile_concurrency),
            tile_queue=whole("OHRC_TILE_QUEUE", default.tile_queue, 0),
            max_streams=whole("OHRC_MAX_STREAMS", default.max_streams),
            max_streams_per_client=whole(
                "OHRC_MAX_STREAMS_PER_CLIENT", default.max_streams_per_client
            ),
        )
        if limits.tile_queue >= limits.api_threads:
            raise AdmissionError(
                f"OHRC_TILE_QUEUE ({limits.tile_queue}) must be less than OHRC_API_THREADS "
                f"({limits.api_threads}): a tile waiting for a rendering slot holds a thread"
            )
        return limits

    @property
    def pool_size(self) -> int:
        """Connections of the request pool: one per request thread, and a few spare."""
        return self.db_pool_size or self.api_threads + 4


class Slots:
    """At most ``size`` holders at once and ``queue`` more waiting up to ``wait_s``
    seconds, then refused. A slot that comes free goes to the waiting clients in turn
    (round robin by client address, first come first served within one): a burst of one
    client waits behind the single requests of the others. The event loop's own: no lock."""

    def __init__(self, name: str, size: int, queue: int, wait_s: float = WAIT_S) -> None:
        self.name, self.size, self.queue, self.wait_s = name, size, queue, wait_s
        self.busy = self.waiting = self.refused = 0
        self._lines: OrderedDict[str, deque[anyio.Event]] = OrderedDict()

    async def enter(self, client: str = "") -> bool:
        """Take a slot, waiting if allowed; False when none came."""
        if self.busy < self.size:
            self.busy += 1
            return True
        if self.full:
            self.refused += 1
            return False
        granted = anyio.Event()
        self._lines.setdefault(client, deque()).append(granted)
        self.waiting += 1
        try:
            with anyio.move_on_after(self.wait_s):
                await granted.wait()
        except BaseException:  # cancelled (the client left): pass on a slot handed over
            if granted.is_set():
                self.leave()
            else:
                self._withdraw(client, granted)
            raise
        if granted.is_set():
            return True
        self._withdraw(client, granted)
        self.refused += 1
        return False

    @property
    def full(self) -> bool:
        """Every slot taken and the queue full: the next request would be refused."""
        return self.busy >= self.size and (self.waiting >= self.queue or self.wait_s <= 0)

    def _withdraw(self, client: str, granted: anyio.Event) -> None:
        line = self._lines[client]
        line.remove(granted)
        self.waiting -= 1
        if not line:
            del self._lines[client]

    def leave(self) -> None:
        """Give the slot back: to the next client in turn, else free."""
        if not self._lines:
            self.busy -= 1
            return
        client, line = next(iter(self._lines.items()))
        line.popleft().set()
        self.waiting -= 1
        if line:
            self._lines.move_to_end(client)
        else:
            del self._lines[client]


@contextmanager
def rendering(request: Request) -> Iterator[None]:
    """Hold one of the application's tile rendering slots (``app.state.rendering``) for
    the block, from a request thread: the thread waits on the event loop like any other
    request; HTTPException 503 with Retry-After when none comes in time."""
    slots: Slots = request.app.state.rendering
    door = request.scope.pop(_DOOR, None)
    if door is not None:  # waiting for a render is not a door's quick work
        anyio.from_thread.run_sync(door.leave)
    if not anyio.from_thread.run(slots.enter, client_address(request.scope)):
        raise HTTPException(
            503,
            f"the server is busy: every {slots.name} slot is taken; retry in {BUSY_RETRY_S} s",
            headers={"Retry-After": str(BUSY_RETRY_S)},
        )
    try:
        yield
    finally:
        anyio.from_thread.run_sync(slots.leave)


class Streams:
    """Open event streams, per client address and in all."""

    def __init__(self, per_client: int, total: int) -> None:
        self.per_client, self.total = per_client, total
        self.open: Counter[str] = Counter()

    def enter(self, address: str) -> int | None:
        """Count a new stream; None when allowed, else the status refusing it (429: this
        client has too many, 503: the server has)."""
        if self.open[address] >= self.per_client:
            return 429
        if sum(self.open.values()) >= self.total:
            return 503
        self.open[address] += 1
        return None

    def leave(self, address: str) -> None:
        self.open[address] -= 1
        if self.open[address] <= 0:
            del self.open[address]


_TILES = re.compile(
    r"/api/(products/[^/]+/tiles/[^/]+/[^/]+/[^/]+\.png|"
    r"dems/[^/]+/tiles/[^/]+/[^/]+/[^/]+\.png)/?"
)
_HEAVY = re.compile(
    r"/api/(pairs/[^/]+/(propose-window|overlap)|pairs/rebuild|products/[^/]+/ground|"
    r"dems/[^/]+/(profile|legend|view3d))/?"
)
_INGEST = re.compile(r"/api/ingest/?")
_EVENTS = re.compile(r"/api/jobs/[^/]+/events/?")


class Admission:
    """ASGI middleware: the computation and ingest slots and the stream caps of the module
    doc, and the doors of tile requests (tiles take their rendering slot
    inside the route: ``rendering``)."""

    def __init__(self, app: ASGIApp, limits: ServiceLimits) -> None:
        self.app = app
        self.doors = Slots(
            "tile", DOORS_PER_SLOT * limits.tile_concurrency, DOOR_QUEUE, DOOR_WAIT_S
        )
        self.heavy = Slots("computation", limits.tile_concurrency, limits.tile_queue)
        self.ingest = Slots("ingest", 1, 0, 0.0)
        self.streams = Streams(limits.max_streams_per_client, limits.max_streams)

    def _slots(self, method: str, path: str) -> Slots | None:
        if _HEAVY.fullmatch(path) and method in ("GET", "POST"):
            return self.heavy
        if method == "POST" and _INGEST.fullmatch(path):
            return self.ingest
        return None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        method, path = scope["method"], scope["path"]
        if method == "GET" and _EVENTS.fullmatch(path):
            await self._stream(scope, receive, send)
            return
        if method == "GET" and _TILES.fullmatch(path):
            await self._tile(scope, receive, send)
            return
        slots = self._slots(method, path)
        if slots is None:
            await self.app(scope, receive, send)
            return
        if not await slots.enter(client_address(scope)):
            await _slots_taken(slots)(scope, receive, send)
            return
        try:
            await self.app(scope, receive, send)
        finally:
            slots.leave()

    async def _tile(self, scope: Scope, receive: Receive, send: Send) -> None:
        """A tile request holds one of the doors (a request thread's quick work: finding
        the tile, answering it kept) until its answer is sent or it waits for a rendering
        slot (``rendering`` gives the door back then)."""
        if not await self.doors.enter(client_address(scope)):
            await _slots_taken(self.doors)(scope, receive, send)
            return
        scope[_DOOR] = self.doors
        try:
            await self.app(scope, receive, send)
        finally:
            if scope.pop(_DOOR, None) is not None:
                self.doors.leave()

    async def _stream(self, scope: Scope, receive: Receive, send: Send) -> None:
        address = client_address(scope)
        refused = self.streams.enter(address)
        if refused is not None:
            detail = (
                f"this client has {self.streams.per_client} event streams open, the most it may"
                if refused == 429
                else f"the server has {self.streams.total} event streams open, the most it serves"
            )
            await busy(
                f"{detail}: close one, or poll GET /api/jobs/{{id}}; retry in {STREAM_RETRY_S} s",
                STREAM_RETRY_S,
                refused,
            )(scope, receive, send)
            return
        try:
            await self.app(scope, receive, send)
        finally:
            self.streams.leave(address)


def _slots_taken(slots: Slots) -> JSONResponse:
    return busy(
        f"the server is busy: every {slots.name} slot is taken; retry in {BUSY_RETRY_S} s",
        BUSY_RETRY_S,
    )


def busy(detail: str, retry_s: int, status: int = 503) -> JSONResponse:
    """A 503 (or 429) answer saying when to retry."""
    return JSONResponse(
        {"detail": detail}, status_code=status, headers={"Retry-After": str(retry_s)}
    )


async def _pool_timeout(_request: Request, exc: Exception) -> JSONResponse:
    return busy(
        f"the server is busy: no database connection came free in time; retry in {BUSY_RETRY_S} s",
        BUSY_RETRY_S,
    )


def install_admission(app: FastAPI, limits: ServiceLimits) -> None:
    """Add the admission middleware, the tile rendering slots (``app.state.rendering``)
    and the 503 answer to a request that waited too long for a database connection."""
    app.state.rendering = Slots("tile rendering", limits.tile_concurrency, limits.tile_queue)
    app.add_exception_handler(PoolTimeoutError, _pool_timeout)
    app.add_middleware(Admission, limits=limits)


UVICORN_OPTIONS: dict[str, Any] = {
    "http": TimedHttpProtocol,  # slow request heads and bodies time out (server.core.slow_clients)
    "timeout_keep_alive": 5,  # an idle keep-alive connection is closed after 5 s
    "timeout_graceful_shutdown": 5,  # open streams and slow clients are cut 5 s after SIGTERM
    "limit_concurrency": 1024,  # connections and tasks at once; beyond, 503
    "h11_max_incomplete_event_size": 16 * 1024,  # h11's buffer for a head in pieces
}
"""How ``ohrc serve`` runs uvicorn: its httptools parser with the slow-client timeouts of
``server.core.slow_clients`` (a request head within 10 s, body pauses of 30 s at most).
Heads past 16 kB are refused by ``server.limits``."""


SWITCH_INTERVAL_S = 0.001
"""How long a thread holding the interpreter lock runs before another waiting one may take
it (Python's default: 5 ms). A request thread gives the lock up at each database call and
each write; when it comes back, a busy thread (a tile being encoded, a listing being
built) keeps the lock up to this long, so a route making 20 such calls waited up to 100 ms
for nothing at 5 ms: measured with the load benchmark (``tests/bench/test_bench_load.py``,
2 cores), the API's p50 fell from 31 to 9 ms and its p99 from 380 to 228 ms at 1 ms."""


def set_request_threads(limits: ServiceLimits) -> None:
    """Size the thread pool of the synchronous routes and set the interpreter's switch
    interval (``SWITCH_INTERVAL_S``); call in the running event loop."""
    anyio.to_thread.current_default_thread_limiter().total_tokens = limits.api_threads
    sys.setswitchinterval(SWITCH_INTERVAL_S)


def client_address(scope) -> str:  # noqa: ANN001 (an ASGI scope)
    """The client's address of an ASGI connection (``unknown`` when the server has none)."""
    client = scope.get("client")
    return str(client[0]) if client else "unknown"
