"""Slow clients: the HTTP protocol ``ohrc serve`` runs uvicorn with closes a connection
whose request does not arrive in time, as a reverse proxy's header and body timeouts do
(nginx ``client_header_timeout``, ``client_body_timeout``).

- The request head (request line and headers) must be complete within ``HEAD_TIMEOUT_S``
  of the connection's opening or of the request's first byte: a client that sends its
  headers a byte at a time ("slowloris") is answered 408 and closed, instead of holding a
  connection for ever.
- The body may pause at most ``BODY_IDLE_S`` between two pieces (the bodies the API takes
  are a few MB at most, ``server.core.limits``); past that the connection is closed and
  the route sees the client gone.
- Between requests, uvicorn's own keep-alive timeout closes an idle connection
  (``server.core.admission.UVICORN_OPTIONS``).
"""

from __future__ import annotations

import asyncio
import logging

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

HEAD_TIMEOUT_S = 10.0
BODY_IDLE_S = 30.0
log = logging.getLogger(__name__)
TIMEOUT_ANSWER = (
    b"HTTP/1.1 408 Request Timeout\r\ncontent-type: text/plain; charset=utf-8\r\n"
    b"connection: close\r\ncontent-length: %d\r\n\r\n%s"
)


class TimedHttpProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with the head and body timeouts of the module doc."""

    _timer: asyncio.TimerHandle | None = None
    _phase = "head"

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm("head", HEAD_TIMEOUT_S)

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self._phase == "body":
            self._arm("body", BODY_IDLE_S)  # a piece came: the pause starts again
        super().data_received(data)

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._arm("head", HEAD_TIMEOUT_S)

    def on_headers_complete(self) -> None:
        super().on_headers_complete()
        self._arm("body", BODY_IDLE_S)

    def on_message_complete(self) -> None:
        super().on_message_complete()
        self._phase = "done"
        self._disarm()

    def _arm(self, phase: str, seconds: float) -> None:
        self._disarm()
        self._phase = phase
        self._timer = self.loop.call_later(seconds, self._timed_out)

    def _disarm(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _timed_out(self) -> None:
        self._timer = None
        if self.transport.is_closing():
            return
        client = f"{self.client[0]}:{self.client[1]}" if self.client else "a client"
        if self._phase == "head":
            log.warning("%s sent no complete request head in %g s: closed", client, HEAD_TIMEOUT_S)
            text = f"the request head did not arrive within {HEAD_TIMEOUT_S:g} s".encode()
            self.transport.write(TIMEOUT_ANSWER % (len(text), text))
        else:
            log.warning("%s paused its request body over %g s: closed", client, BODY_IDLE_S)
        self.transport.close()
