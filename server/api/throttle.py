"""Brute-force throttling of sign-ins, per client address, with exponential back-off.

Every access token or session cookie that a client presents and that is not accepted (a
wrong token at ``/login`` or in ``Authorization: Bearer``, a cookie this server did not
sign) counts as a failure of the client's address. The first ``FREE_FAILURES`` cost
nothing; each further one locks the address out for ``BASE_S`` seconds, doubled at every
failure up to ``MAX_S``. While locked out, tokens from that address are not even checked:
the answer is 429 with ``Retry-After`` (so guessing gets no faster by sending more).
Signed-in browsers are not locked out: a live session cookie, which nobody can forge,
is still accepted. Each lock-out is logged (``ohrc.throttle``, a warning). An address
forgets its failures ``FORGET_S`` after the last one, or at its next accepted token.

The address is the connection's peer as uvicorn reports it: behind a reverse proxy on the
same host, uvicorn takes the client's from ``X-Forwarded-For`` (its ``--proxy-headers``
default trusts 127.0.0.1 only); otherwise every client behind the proxy shares one address.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

log = logging.getLogger("ohrc.throttle")

FREE_FAILURES = 5
BASE_S = 1.0
MAX_S = 900.0
FORGET_S = 3600.0
MAX_ADDRESSES = 10_000
"""Addresses remembered at most (the least recently seen is forgotten first)."""


@dataclass
class _Record:
    failures: int = 0
    until: float = 0.0
    last: float = 0.0


class Throttle:
    """Failures and lock-outs per client address (thread-safe)."""

    def __init__(
        self,
        free: int = FREE_FAILURES,
        base_s: float = BASE_S,
        max_s: float = MAX_S,
        forget_s: float = FORGET_S,
        clock: Callable[[], float] = time.monotonic,
        capacity: int = MAX_ADDRESSES,
    ) -> None:
        self.free, self.base_s, self.max_s, self.forget_s = free, base_s, max_s, forget_s
        self.clock, self.capacity = clock, capacity
        self._records: OrderedDict[str, _Record] = OrderedDict()
        self._lock = threading.Lock()

    def wait(self, address: str) -> float:
        """Seconds until ``address`` may try again (0: now)."""
        with self._lock:
            record = self._current(address)
            return 0.0 if record is None else max(0.0, record.until - self.clock())

    def failed(self, address: str, what: str = "access token") -> float:
        """Count a failure of ``address``; the lock-out it earns (seconds, 0: none)."""
        now = self.clock()
        with self._lock:
            record = self._current(address) or _Record()
            record.failures += 1
            record.last = now
            self._records[address] = record
            self._records.move_to_end(address)
            while len(self._records) > self.capacity:
                self._records.popitem(last=False)
            beyond = record.failures - self.free
            if beyond <= 0:
                return 0.0
            locked = min(self.max_s, self.base_s * 2.0 ** min(beyond - 1, 60))
            record.until = now + locked
            failures = record.failures
        log.warning(
            "%s refused %d times from %s: its sign-ins are refused for %.0f s (HTTP 429)",
            what,
            failures,
            address,
            locked,
        )
        return locked

    def succeeded(self, address: str) -> None:
        """Forget the failures of ``address`` (it presented an accepted token)."""
        if address in self._records:
            with self._lock:
                self._records.pop(address, None)

    def forget(self) -> None:
        """Forget every address."""
        with self._lock:
            self._records.clear()

    def _current(self, address: str) -> _Record | None:
        record = self._records.get(address)
        if record is not None and self.clock() - record.last > self.forget_s:
            del self._records[address]
            return None
        return record


def retry_after(seconds: float) -> str:
    """A ``Retry-After`` value: whole seconds, at least 1."""
    return str(max(1, math.ceil(seconds)))
