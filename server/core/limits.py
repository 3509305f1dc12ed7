"""Request limits and short error answers.

- Heads: the path, query and headers of a request may take ``MAX_HEAD_BYTES`` together
  (431 beyond).
- Bodies: at most ``DEFAULT_BODY_BYTES`` per request, or the route's figure in
  ``BODY_LIMITS`` (a job, whose transects may be long GeoJSON lines, and profiles, up to
  10 000 vertices). A request whose ``Content-Length`` says more is answered 413 before its
  body is read; one sending more than it said, or chunks past the limit, 413 as soon as
  they pass it. The API takes no uploads.
- JSON bodies: numbers must be finite (``NaN``, ``Infinity`` and numbers past the float
  range such as ``1e400``, which Python's parser turns into infinities, are refused) and
  arrays and objects may nest ``MAX_JSON_DEPTH`` deep: 422 naming the field. Python's
  parser accepts both, and the answer explaining the error could not be written (JSON has
  no NaN).
- Error answers never echo the request: FastAPI's 422 lists each field error with its
  ``input``; here it keeps the type, the location and the message (at most
  ``MAX_MESSAGE_CHARS``), and ``MAX_ERRORS`` errors. Other 4xx messages are cut to
  ``MAX_DETAIL_CHARS``.
- Lists and counts the schemas bound (``server.schemas``, ``server.jobs.schemas``): paths
  per ingest (``MAX_INGEST_PATHS``; files per ingest request ``MAX_INGEST_FILES``), DEMs
  per mosaic, profile vertices, job parameters, transect numbers (``MAX_TRANSECT_NUMBERS``).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from typing import Any

import anyio
from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.datastructures import Headers
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.core.file_access import json_depth

KIB = 1024
DEFAULT_BODY_BYTES = 64 * KIB
BODY_LIMITS: tuple[tuple[str, re.Pattern[str], int], ...] = (
    ("POST", re.compile(r"/api/jobs/?"), 1024 * KIB),
    ("POST", re.compile(r"/api/dems/[^/]+/profiles?/?"), 1024 * KIB),
)
"""(method, path, bytes) of the routes that take more than the default."""
MAX_HEAD_BYTES = 16 * KIB
"""Largest request path, query and headers together (431 beyond)."""
MAX_JSON_DEPTH = 32
"""Deepest nesting of arrays and objects in a JSON body (GeoJSON needs 5)."""
MAX_ERRORS = 20
MAX_MESSAGE_CHARS = 1000
MAX_DETAIL_CHARS = 1000
MAX_INGEST_PATHS = 64
MAX_INGEST_FILES = 20_000
"""Files one ``POST /api/ingest`` reads at most; ``ohrc ingest`` has no limit."""
MAX_MOSAIC_DEMS = 32
MAX_PARAMETERS = 64
MAX_TRANSECT_NUMBERS = 20_000
"""Numbers (two per vertex) a job's ``transects`` GeoJSON may hold."""
_THREAD_BYTES = 64 * KIB
"""Bodies larger than this are checked in a worker thread, off the event loop."""
_BODY_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def body_limit(method: str, path: str) -> int:
    """The largest body (bytes) a request to ``path`` may send."""
    for wanted, pattern, limit in BODY_LIMITS:
        if method == wanted and pattern.fullmatch(path):
            return limit
    return DEFAULT_BODY_BYTES


class RequestLimits:
    """ASGI middleware: the body limits and the JSON checks of the module doc."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        head = (
            len(scope.get("raw_path") or b"")
            + len(scope.get("query_string") or b"")
            + sum(len(name) + len(value) + 4 for name, value in scope["headers"])
        )
        if head > MAX_HEAD_BYTES:
            await JSONResponse(
                {
                    "detail": f"the request's path and headers are larger than "
                    f"{MAX_HEAD_BYTES:,} bytes"
                },
                status_code=431,
                headers={"Connection": "close"},
            )(scope, receive, send)
            return
        headers = Headers(scope=scope)
        declared = headers.get("content-length")
        chunked = "chunked" in headers.get("transfer-encoding", "").lower()
        if declared is None and not chunked and scope["method"] not in _BODY_METHODS:
            await self.app(scope, receive, send)  # no body: SSE streams, tiles, pages
            return
        limit = body_limit(scope["method"], scope["path"])
        if declared is not None and (not declared.isdigit() or int(declared) > limit):
            await _too_large(limit)(scope, receive, send)
            return
        body, disconnected = bytearray(), False
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                disconnected = True
                break
            body += message.get("body", b"")
            if len(body) > limit:
                await _too_large(limit)(scope, receive, send)
                return
            if not message.get("more_body", False):
                break
        if body and _is_json(headers.get("content-type")):
            data = bytes(body)
            problem = (
                json_problem(data)
                if len(data) <= _THREAD_BYTES
                else await anyio.to_thread.run_sync(json_problem, data)
            )
            if problem is not None:
                await JSONResponse({"detail": [problem]}, status_code=422)(scope, receive, send)
                return
        await self.app(scope, _replay(bytes(body), disconnected, receive), send)


def _replay(body: bytes, disconnected: bool, receive: Receive) -> Receive:
    """A receive channel giving the buffered body once, then the connection's messages."""
    given = False

    async def replayed() -> Message:
        nonlocal given
        if not given:
            given = True
            if disconnected:
                return {"type": "http.disconnect"}
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()

    return replayed


def _too_large(limit: int) -> JSONResponse:
    return JSONResponse(
        {"detail": f"the request body is larger than this route takes ({limit:,} bytes)"},
        status_code=413,
        headers={"Connection": "close"},
    )


def _is_json(content_type: str | None) -> bool:
    """Whether FastAPI reads the body as JSON (it does without a content type too)."""
    if not content_type:
        return True
    kind = content_type.split(";", 1)[0].strip().lower()
    return kind == "application/json" or kind.endswith("+json")


# --- JSON bodies ------------------------------------------------------------------------


class _NonFinite:
    """Stands for a number JSON cannot hold, found while parsing."""


_NON_FINITE = _NonFinite()


def _number(text: str) -> float | _NonFinite:
    value = float(text)
    return value if math.isfinite(value) else _NON_FINITE


def json_problem(body: bytes) -> dict[str, Any] | None:
    """A 422 error (type, loc, msg) for a JSON body nested too deep or holding a number
    that is not finite; None when it has neither (or is not JSON: FastAPI answers that)."""
    depth = json_depth(body)
    if depth > MAX_JSON_DEPTH:
        return {
            "type": "json_too_deep",
            "loc": ["body"],
            "msg": f"the JSON body nests {depth} levels deep, more than {MAX_JSON_DEPTH}",
        }
    try:
        data = json.loads(body, parse_constant=lambda _: _NON_FINITE, parse_float=_number)
    except (ValueError, RecursionError):
        return None
    for loc, value in _leaves(data):
        if value is _NON_FINITE:
            return {
                "type": "finite_number",
                "loc": ["body", *loc],
                "msg": "must be a finite number (NaN, Infinity and numbers beyond "
                "+/-1.8e308 are not)",
            }
    return None


def _leaves(data: Any) -> Iterator[tuple[list[str | int], Any]]:
    """(location, value) of every scalar of decoded JSON, depth first (no recursion)."""
    stack: list[tuple[list[str | int], Any]] = [([], data)]
    while stack:
        loc, value = stack.pop()
        if isinstance(value, dict):
            stack.extend((loc + [key], item) for key, item in reversed(value.items()))
        elif isinstance(value, list):
            stack.extend((loc + [index], item) for index, item in reversed(list(enumerate(value))))
        else:
            yield loc, value


def count_numbers(data: Any) -> int:
    """How many numbers decoded JSON holds (booleans aside)."""
    return sum(
        isinstance(value, int | float) and not isinstance(value, bool) for _, value in _leaves(data)
    )


# --- error answers ----------------------------------------------------------------------


def clip(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters (an ellipsis marks the cut)."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


async def validation_answer(_request: Request, exc: Exception) -> JSONResponse:
    """FastAPI's 422 without the inputs: each error's type, location and message."""
    assert isinstance(exc, RequestValidationError)
    errors = [
        {
            "type": str(error.get("type", "value_error")),
            "loc": [
                part if isinstance(part, int) else clip(str(part), 100)
                for part in error.get("loc", ())
            ],
            "msg": clip(str(error.get("msg", "")), MAX_MESSAGE_CHARS),
        }
        for error in exc.errors()[:MAX_ERRORS]
    ]
    return JSONResponse({"detail": errors}, status_code=422)


async def short_http_answer(request: Request, exc: Exception) -> Response:
    """Starlette's answer to an HTTPException, its message cut to MAX_DETAIL_CHARS."""
    assert isinstance(exc, StarletteHTTPException)
    if isinstance(exc.detail, str) and len(exc.detail) > MAX_DETAIL_CHARS:
        exc = StarletteHTTPException(
            exc.status_code, clip(exc.detail, MAX_DETAIL_CHARS), exc.headers
        )
    return await http_exception_handler(request, exc)


def install_limits(app: FastAPI) -> None:
    """Add the request limits and the short error answers to ``app``."""
    app.add_exception_handler(RequestValidationError, validation_answer)
    app.add_exception_handler(StarletteHTTPException, short_http_answer)
    app.add_middleware(RequestLimits)
