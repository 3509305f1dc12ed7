"""Server-sent events of a job's progress (``text/event-stream``).

The stream sends an ``event: job`` whose data is the job (as ``GET /api/jobs/{id}`` minus
the stages) each time it changes, a comment line every ``KEEPALIVE_S`` of silence so
proxies keep the connection open, and a final ``event: end`` once the job has finished or
was deleted. A browser's ``EventSource`` reconnects by itself (``retry``). The job is read
by the process's one reader of job changes (``server.jobs.broadcast``): a stream holds no
database connection, and notices within ``DISCONNECT_CHECK_S`` that its client has gone.
"""

from __future__ import annotations

import json
import time
from collections.abc import AsyncIterator
from typing import Any

from starlette.requests import Request

from server.jobs.broadcast import GONE, Timeout, Watch
from server.jobs.queue import FINISHED

KEEPALIVE_S = 15.0
RETRY_MS = 2000
DISCONNECT_CHECK_S = 1.0


def format_event(event: str, data: Any, event_id: int | None = None) -> str:
    """One server-sent event."""
    head = f"id: {event_id}\n" if event_id is not None else ""
    return f"{head}event: {event}\ndata: {json.dumps(data, default=str)}\n\n"


async def job_events(
    request: Request, watch: Watch, job: dict[str, Any] | None
) -> AsyncIterator[str]:
    """Events of the watched job, starting from its first read ``job``, until it finishes,
    is deleted or the client goes away; the watch is closed at the end."""
    try:
        yield f"retry: {RETRY_MS}\n\n"
        last, count, quiet_since = None, 0, time.monotonic()
        while True:
            if job is GONE:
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
            got = await watch.next(DISCONNECT_CHECK_S)
            if await request.is_disconnected():
                return
            if not isinstance(got, Timeout):
                job = got
    finally:
        watch.close()
