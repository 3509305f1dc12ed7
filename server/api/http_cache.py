"""Conditional GET: answers with an ETag, and 304 Not Modified when the client has it."""
from __future__ import annotations

from collections.abc import Callable

from fastapi import Request, Response

TILE_CACHE = "private, max-age=3600"
"""Cache-Control of image and DEM tiles. Tiles change only when their image is re-ingested
changed (their ETag then changes)."""


def if_none_match(request: Request, etag: str) -> bool:
    """True when the request's If-None-Match names ``etag`` (weak or strong) or is "*"."""
    header = request.headers.get("if-none-match")
    if header is None:
        return False
    tags = {tag.strip().removeprefix("W/") for tag in header.split(",")}
    return "*" in tags or etag in tags


def cached(request: Request, etag: str, cache_control: str, media_type: str,
           body: Callable[[], bytes]) -> Response:
    """The body (built only when needed) with its ETag and Cache-Control, or 304."""
    headers = {"ETag": etag, "Cache-Control": cache_control}
    if if_none_match(request, etag):
        return Response(status_code=304, headers=headers)
    return Response(body(), media_type=media_type, headers=headers)
