"""Conditional GET: answers with an ETag, and 304 Not Modified when the client has it.

Rendered tiles (image and DEM) are also kept in a process-wide LRU by ETag, at most
``MAX_KEPT_BYTES``: a tile another viewer asked for is not rendered again, and is answered
without waiting for a rendering slot (only a tile to render takes one:
``server.core.admission.rendering``). Their ETags name the file version and every
rendering parameter, so a kept tile is never stale.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable

from fastapi import Request, Response

from server.core.admission import rendering

TILE_CACHE = "private, max-age=3600"
"""Cache-Control of image and DEM tiles. Tiles change only when their image is re-ingested
changed (their ETag then changes)."""


MAX_KEPT_BYTES = 64 * 1024 * 1024
MAX_KEPT_ANSWER = 2 * 1024 * 1024
"""Answers larger than this are not kept."""


class _Kept:
    """Rendered answers by (media type, ETag), least recently used first out."""

    def __init__(self, limit: int) -> None:
        self.limit, self.size = limit, 0
        self._answers: OrderedDict[tuple[str, str], bytes] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple[str, str]) -> bytes | None:
        with self._lock:
            content = self._answers.get(key)
            if content is not None:
                self._answers.move_to_end(key)
            return content

    def put(self, key: tuple[str, str], content: bytes) -> None:
        if len(content) > MAX_KEPT_ANSWER:
            return
        with self._lock:
            if key in self._answers:
                return
            self._answers[key] = content
            self.size += len(content)
            while self.size > self.limit:
                _, dropped = self._answers.popitem(last=False)
                self.size -= len(dropped)

    def clear(self) -> None:
        with self._lock:
            self._answers.clear()
            self.size = 0


KEPT = _Kept(MAX_KEPT_BYTES)


def if_none_match(request: Request, etag: str) -> bool:
    """True when the request's If-None-Match names ``etag`` (weak or strong) or is "*"."""
    header = request.headers.get("if-none-match")
    if header is None:
        return False
    tags = {tag.strip().removeprefix("W/") for tag in header.split(",")}
    return "*" in tags or etag in tags


def cached(
    request: Request,
    etag: str,
    cache_control: str,
    media_type: str,
    body: Callable[[], bytes],
    keep: bool = False,
) -> Response:
    """The body (built only when needed) with its ETag and Cache-Control, or 304. With
    ``keep`` (an ETag that names its content whatever the catalog: a rendered tile), the
    body is kept in ``KEPT`` and served from there next time; it is built holding a
    rendering slot (503 with Retry-After when none comes in time)."""
    headers = {"ETag": etag, "Cache-Control": cache_control}
    if if_none_match(request, etag):
        return Response(status_code=304, headers=headers)
    if not keep:
        return Response(body(), media_type=media_type, headers=headers)
    key = (media_type, etag)
    content = KEPT.get(key)
    if content is None:
        with rendering(request):
            content = body()
        KEPT.put(key, content)
    return Response(content, media_type=media_type, headers=headers)
