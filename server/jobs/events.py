"""Server-sent events of a job's progress (``text/event-stream``).

The stream polls the job row and sends an ``event: job`` whose data is the job (as
``GET /api/jobs/{id}`` minus the stages) each time it changes, a comment line every
``KEEPALIVE_S`` of silence so proxies keep the connection open, and a final ``event: end``
once the job has finished. A browser's ``EventSource`` reconnects by itself (``retry``).
"""
from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

from starlette.concurrency import run_in_threadpool
from starlette.requests import Request

from server.jobs.queue import FINISHED

POLL_S = 0.25
KEEPALIVE_S = 15.0
RETRY_MS = 2000


def format_event(event: str, data: Any, event_id: int | None = None) -> str:
    """One server-sent event."""
    head = f"id: {event_id}\n" if event_id is not None else ""
    return f"{head}event: {event}\ndata: {json.dumps(data, default=str)}\n\n"


async def job_events(request: Request, load: Callable[[], dict[str, Any] | None],
                     poll_s: float = POLL_S) -> AsyncIterator[str]:
    """Events of the job ``load`` returns (None once it is gone) until it finishes or the
    client goes away."""
    yield f"retry: {RETRY_MS}\n\n"
    last, count, quiet_since = None, 0, time.monotonic()
    while not await request.is_disconnected():
        job = await run_in_threadpool(load)
        if job is None:
            yield format_event("end", {"reason": "the job was deleted"})
            return
        text = json.dumps(job, default=str, sort_keys=True)
        if text != last:
            count += 1
            last, quiet_since = text, time.monotonic()
            yield format_event("job", job, count)
        elif time.monotonic() - quiet_since > KEEPALIVE_S:
            quiet_since = time.monotonic()
            yield ": keep-alive\n\n"
        if job["state"] in FINISHED:
            yield format_event("end", {"state": job["state"]})
            return
        await asyncio.sleep(poll_s)
