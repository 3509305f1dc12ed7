"""Browser sessions: a signed cookie naming a session the server keeps in memory.

Signing in at ``/login`` with an accepted token starts a session: a random id (128 bits)
and its issue time, kept in this process's memory with the digest of the token that opened
it. The cookie carries ``v1.<id>.<issue time>.<signature>``, the signature an HMAC-SHA256
of the rest under a key drawn at start (never the token, nor anything derived from it). A
cookie is accepted while its signature is right, its session is kept, the token that opened
it is still configured, and it is younger than the lifetime (``OHRC_SESSION_DAYS``, 7 days
by default). ``/logout`` ends the session; removing its token ends it (``Access.set_tokens``);
restarting the server ends every session (browsers sign in again). Sessions live in one
process: several API processes behind one address would each need their own sign-in.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Collection
from dataclasses import dataclass
from enum import Enum

from server.core.settings import SESSION_DAYS

MAX_SESSIONS = 10_000
"""Sessions kept at most; beyond, the oldest ends."""
CLOCK_SKEW_S = 60.0
_VERSION = "v1"


class Verdict(Enum):
    """What a presented cookie is: a live session, one that has ended (expired, signed
    out, its token removed, the server restarted), or not one this server signed."""

    LIVE = "live"
    ENDED = "ended"
    FORGED = "forged"


@dataclass(frozen=True)
class _Session:
    token: bytes  # digest of the token that opened it
    issued: int  # Unix time, seconds


class Sessions:
    """The sessions of one application process (thread-safe)."""

    def __init__(
        self,
        max_age_s: float = SESSION_DAYS * 86400,
        clock: Callable[[], float] = time.time,
        limit: int = MAX_SESSIONS,
    ) -> None:
        self.max_age_s, self.clock, self.limit = max_age_s, clock, limit
        self._key = secrets.token_bytes(32)
        self._live: OrderedDict[str, _Session] = OrderedDict()
        self._lock = threading.Lock()

    def start(self, token: bytes) -> str:
        """Start a session for the token of digest ``token``; the cookie's value."""
        session_id = secrets.token_urlsafe(16)
        issued = int(self.clock())
        with self._lock:
            self._live[session_id] = _Session(token, issued)
            while len(self._live) > self.limit:
                self._live.popitem(last=False)
        body = f"{_VERSION}.{session_id}.{issued}"
        return f"{body}.{self._sign(body)}"

    def check(self, cookie: str, tokens: Collection[bytes]) -> Verdict:
        """The verdict on a presented cookie; ``tokens``: digests of the tokens in force."""
        session_id, issued = self._verified(cookie)
        if session_id is None:
            return Verdict.FORGED
        with self._lock:
            session = self._live.get(session_id)
            if session is None or session.issued != issued:
                return Verdict.ENDED
            now = self.clock()
            if (
                session.token not in tokens
                or now - issued > self.max_age_s
                or issued > now + CLOCK_SKEW_S
            ):
                del self._live[session_id]
                return Verdict.ENDED
        return Verdict.LIVE

    def end(self, cookie: str) -> bool:
        """End the session of a cookie this server signed; whether one was live."""
        session_id, _ = self._verified(cookie)
        with self._lock:
            return session_id is not None and self._live.pop(session_id, None) is not None

    def keep_tokens(self, tokens: Collection[bytes]) -> int:
        """End the sessions opened with a token no longer in force; how many ended."""
        with self._lock:
            gone = [sid for sid, session in self._live.items() if session.token not in tokens]
            for session_id in gone:
                del self._live[session_id]
        return len(gone)

    def __len__(self) -> int:
        return len(self._live)

    def _sign(self, body: str) -> str:
        mac = hmac.new(self._key, body.encode("ascii"), hashlib.sha256).digest()
        return base64.urlsafe_b64encode(mac).decode("ascii").rstrip("=")

    def _verified(self, cookie: str) -> tuple[str | None, int]:
        """(session id, issue time) of a cookie whose signature is right, else (None, 0)."""
        parts = cookie.split(".")
        if (
            len(parts) != 4
            or parts[0] != _VERSION
            or not parts[2].isdigit()
            or not (cookie.isascii() and len(cookie) < 200)
        ):
            return None, 0
        body = ".".join(parts[:3])
        if not hmac.compare_digest(self._sign(body), parts[3]):
            return None, 0
        return parts[1], int(parts[2])
