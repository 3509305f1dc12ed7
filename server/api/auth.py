"""Access control of requests: access tokens for the API, a login page for browsers, CORS.
The access settings (tokens, origins, the host check) are read by ``server.core.access``.

- With no token configured every call is open (``ohrc serve`` then listens on loopback
  only: ``server.core.access.check_listen_host``).
- With tokens (``OHRC_API_TOKEN`` and/or ``OHRC_API_TOKEN_FILE``) every request under
  ``/api`` needs one, except ``OPEN_PATHS`` (the health
  check, for load balancers and container health checks). A client sends
  ``Authorization: Bearer <token>``; a browser signs in once at ``GET /login`` and then
  carries the session cookie ``COOKIE`` (HttpOnly, SameSite=Strict, Secure over HTTPS): a
  signed session id with its issue time, checked against the sessions this process keeps
  (``server.api.sessions``: they last ``OHRC_SESSION_DAYS``, end at ``GET /logout``, when their
  token is removed, and at a restart). The check is one ASGI middleware in front of every
  route, so routers added later are covered without a line of their own. Tokens are
  compared in constant time with every configured token (``hmac.compare_digest`` over
  SHA-256 digests, so neither the position nor the length of a match shows in the timing).
- Refused tokens and forged cookies are throttled per client address (``server.api.throttle``:
  exponential back-off, 429 with ``Retry-After``, logged).
- Static web files, ``/docs`` and ``/openapi.json`` stay readable: the front end loads,
  and its API calls answer 401 until the browser has signed in.
- CORS is off unless ``OHRC_CORS_ORIGINS`` lists origins (comma-separated,
  ``scheme://host[:port]``); then exactly those may call the API from a browser.
"""

from __future__ import annotations

import functools
import hashlib
import hmac
import html
import logging
import posixpath
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Annotated, Any
from urllib.parse import parse_qs

from fastapi import APIRouter, FastAPI, Query, Request
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.datastructures import Headers
from starlette.requests import cookie_parser
from starlette.types import ASGIApp, Receive, Scope, Send

from server.api.sessions import SESSION_DAYS, Sessions, Verdict
from server.api.throttle import Throttle, retry_after
from server.core.access import AccessConfigError, access_tokens
from server.core.admission import client_address

log = logging.getLogger(__name__)

COOKIE = "ohrc_session"
OPEN_PATHS = frozenset({"/api/health"})
"""API paths answered without a token."""
MAX_LOGIN_BODY = 8192


def _digest(text: str) -> bytes:
    return hashlib.sha256(text.encode("utf-8", "surrogateescape")).digest()


@dataclass(frozen=True)
class AccessKeys:
    """Digests of the accepted tokens."""

    tokens: tuple[bytes, ...]

    @classmethod
    def of(cls, tokens: Iterable[str]) -> AccessKeys:
        return cls(tuple(map(_digest, tokens)))

    def match(self, presented: str) -> bytes | None:
        """The digest of the token ``presented`` is, compared with every one (None: none)."""
        given, found = _digest(presented), None
        for value in self.tokens:  # no early exit: the time does not depend on which matched
            if hmac.compare_digest(given, value):
                found = value
        return found

    def accepts_token(self, presented: str) -> bool:
        """Whether ``presented`` is one of the tokens, compared with every one."""
        return self.match(presented) is not None


class Outcome(Enum):
    """What the gate makes of a request's credentials."""

    ALLOWED = "allowed"
    MISSING = "missing"  # none presented
    REFUSED = "refused"  # a wrong token or a forged cookie (counted by the throttle)
    ENDED = "ended"  # a session cookie whose session has ended
    THROTTLED = "throttled"  # the address is locked out: not checked


class Access:
    """The access state of one application: the tokens in force, the browser sessions
    (``server.api.sessions``) and the sign-in throttle (``server.api.throttle``)."""

    def __init__(
        self,
        tokens: Sequence[str],
        session_max_age_s: float = SESSION_DAYS * 86400,
        throttle: Throttle | None = None,
    ) -> None:
        self.keys = AccessKeys.of(tokens)
        self.sessions = Sessions(session_max_age_s)
        self.throttle = throttle or Throttle()

    @property
    def enabled(self) -> bool:
        """Whether tokens are configured (else access is open)."""
        return bool(self.keys.tokens)

    def set_tokens(self, tokens: Sequence[str]) -> None:
        """Put these tokens in force; the sessions of removed tokens end at once."""
        self.keys = AccessKeys.of(tokens)
        ended = self.sessions.keep_tokens(self.keys.tokens)
        log.info("access tokens reloaded: %d in force, %d sessions ended", len(tokens), ended)

    def check(self, headers: Headers, address: str) -> tuple[Outcome, float]:
        """The outcome for a request with these headers from ``address`` and, when
        throttled, the seconds to wait."""
        cookie = cookie_parser(headers.get("cookie", "")).get(COOKIE)
        verdict = self.sessions.check(cookie, self.keys.tokens) if cookie else None
        if verdict is Verdict.LIVE:
            return Outcome.ALLOWED, 0.0
        scheme, _, credential = headers.get("authorization", "").partition(" ")
        bearer = scheme.lower() == "bearer"
        if not bearer and verdict is not Verdict.FORGED:
            presented = "authorization" in headers or verdict is Verdict.ENDED
            return (
                Outcome.ENDED
                if verdict is Verdict.ENDED
                else Outcome.REFUSED
                if presented
                else Outcome.MISSING
            ), 0.0
        wait = self.throttle.wait(address)
        if wait > 0:
            return Outcome.THROTTLED, wait
        if bearer and self.keys.match(credential.strip()) is not None:
            self.throttle.succeeded(address)
            return Outcome.ALLOWED, 0.0
        self.throttle.failed(address, "access token" if bearer else "session cookie")
        return Outcome.REFUSED, 0.0

    def sign_in(self, token: str, address: str) -> tuple[str | None, float]:
        """A new session's cookie value for an accepted ``token`` (None when refused), and
        the seconds to wait when ``address`` is locked out (then the token is not checked)."""
        wait = self.throttle.wait(address)
        if wait > 0:
            return None, wait
        digest = self.keys.match(token)
        if digest is None:
            self.throttle.failed(address, "sign-in token")
            return None, 0.0
        self.throttle.succeeded(address)
        return self.sessions.start(digest), 0.0


def needs_key(path: str) -> bool:
    """Whether a request path is an API path that needs a token (its spellings with
    repeated slashes, dot segments or capitals count as the API path they look like)."""
    spellings = {path, posixpath.normpath(re.sub(r"/+", "/", path) or "/")}
    return any(
        (p.lower() == "/api" or p.lower().startswith("/api/")) and p not in OPEN_PATHS
        for p in spellings
    )


_DETAILS = {
    Outcome.MISSING: "this server needs an access token",
    Outcome.REFUSED: "the access token is not accepted",
    Outcome.ENDED: "the session has ended (expired or signed out)",
}


class AccessGate:
    """ASGI middleware answering 401 to API requests without an accepted token or live
    session, and 429 to those from an address locked out by the throttle."""

    def __init__(self, app: ASGIApp, access: Access) -> None:
        self.app, self.access = app, access

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket") or not needs_key(scope["path"]):
            await self.app(scope, receive, send)
            return
        outcome, wait = self.access.check(Headers(scope=scope), client_address(scope))
        if outcome is Outcome.ALLOWED:
            await self.app(scope, receive, send)
            return
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008})
            return
        if outcome is Outcome.THROTTLED:
            response = JSONResponse(
                {
                    "detail": "too many refused access tokens from this address: try again "
                    f"in {retry_after(wait)} s"
                },
                status_code=429,
                headers={"Retry-After": retry_after(wait)},
            )
        else:
            response = JSONResponse(
                {
                    "detail": f"{_DETAILS[outcome]}: send 'Authorization: Bearer <token>', or "
                    "sign in at /login"
                },
                status_code=401,
                headers={"WWW-Authenticate": "Bearer"},
            )
        await response(scope, receive, send)


# --- the application ------------------------------------------------------------------


def install_access(
    app: FastAPI,
    tokens: Sequence[str],
    origins: Sequence[str],
    session_max_age_s: float = SESSION_DAYS * 86400,
) -> Access:
    """Add the login routes, the token gate (with tokens) and CORS (with origins) to
    ``app``; call before mounting the static files at ``/``. The access state is also
    ``app.state.access``."""
    access = Access(tokens, session_max_age_s)
    app.state.access = access
    app.include_router(login_router(access))
    if access.enabled:
        app.add_middleware(AccessGate, access=access)
        _document_security(app)
    if origins:  # outermost: answers preflight requests, and adds its headers to 401s
        app.add_middleware(
            CORSMiddleware,
            allow_origins=list(origins),
            allow_credentials=True,
            allow_methods=["GET", "POST", "PUT", "DELETE"],
            allow_headers=["Authorization", "Content-Type", "Range"],
            expose_headers=["Content-Range", "Accept-Ranges", "Content-Length", "Retry-After"],
        )
    return access


def reload_tokens_on_hangup(access: Access, environ: Mapping[str, str]) -> bool:
    """Re-read ``OHRC_API_TOKEN`` and ``OHRC_API_TOKEN_FILE`` from ``environ`` at each
    SIGHUP (``kill -HUP <pid>``): removed tokens, and their sessions, stop working at once.
    A file that cannot be used, or holds no token, is logged and the tokens in force are
    kept. Call from the running event loop of the main thread; False where signals
    cannot be handled there."""
    import asyncio
    import signal

    def reload() -> None:
        try:
            tokens = access_tokens(environ)
        except AccessConfigError as exc:
            log.error("SIGHUP: the access tokens are kept: %s", exc)
            return
        if not tokens:
            log.error(
                "SIGHUP: no access token configured any more: the tokens are kept "
                "(restart to open access)"
            )
            return
        access.set_tokens(tokens)

    try:
        asyncio.get_running_loop().add_signal_handler(signal.SIGHUP, reload)
    except (AttributeError, NotImplementedError, RuntimeError, ValueError):
        return False
    return True


def login_router(access: Access) -> APIRouter:
    """``GET /login`` (the form), ``POST /login`` (check, start a session, go on to the
    page asked for) and ``GET /logout`` (end it); with no tokens, access is open and said
    so."""
    router = APIRouter(include_in_schema=False)

    @router.get("/login", response_class=HTMLResponse)
    def login_form(next_page: Annotated[str, Query(alias="next")] = "/") -> HTMLResponse:
        return _login_page(
            _local(next_page), "" if access.enabled else "This server needs no access token."
        )

    @router.post("/login")
    async def login(request: Request) -> Response:
        body = await _small_body(request)
        if body is None:
            return _login_page("/", "The form is too large.", 413)
        form = parse_qs(body.decode("utf-8", "replace"))
        token, target = form.get("token", [""])[0].strip(), _local(form.get("next", ["/"])[0])
        if not access.enabled:
            return RedirectResponse(target, status_code=303)
        cookie, wait = access.sign_in(token, client_address(request.scope))
        if wait > 0:
            page = _login_page(
                target,
                f"Too many refused tokens from this address: try again in {retry_after(wait)} s.",
                429,
            )
            page.headers["Retry-After"] = retry_after(wait)
            return page
        if cookie is None:
            return _login_page(target, "This token is not accepted.", 401)
        response = RedirectResponse(target, status_code=303)
        response.set_cookie(
            COOKIE,
            cookie,
            max_age=int(access.sessions.max_age_s),
            path="/",
            httponly=True,
            samesite="strict",
            secure=request.url.scheme == "https",
        )
        return response

    @router.get("/logout")
    def logout(request: Request) -> Response:
        cookie = request.cookies.get(COOKIE)
        if cookie:
            access.sessions.end(cookie)
        response = RedirectResponse("/login", status_code=303)
        response.delete_cookie(COOKIE, path="/", httponly=True, samesite="strict")
        return response

    return router


async def _small_body(request: Request) -> bytes | None:
    """The request body, or None once it passes MAX_LOGIN_BODY bytes."""
    body = b""
    async for chunk in request.stream():
        body += chunk
        if len(body) > MAX_LOGIN_BODY:
            return None
    return body


def _local(target: str) -> str:
    """``target`` if it is a path on this server (``/...``), else ``/``: no open redirect."""
    if target.startswith("/") and not target.startswith(("//", "/\\")) and target.isprintable():
        return target
    return "/"


def _login_page(target: str, message: str, status: int = 200) -> HTMLResponse:
    note = f'<p class="note">{html.escape(message)}</p>' if message else ""
    return HTMLResponse(
        status_code=status,
        headers={"Cache-Control": "no-store"},
        content=f"""\
<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Sign in: OHRC DEM Studio</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>body {{ font-family: system-ui, sans-serif; margin: 4rem auto; max-width: 26rem; }}
input {{ width: 100%; padding: 0.4rem; margin: 0.4rem 0 1rem; }} .note {{ color: #a00; }}</style>
</head><body><h1>OHRC DEM Studio</h1>{note}
<form method="post" action="/login">
<label for="token">Access token</label>
<input id="token" name="token" type="password" autocomplete="current-password" autofocus>
<input type="hidden" name="next" value="{html.escape(target, quote=True)}">
<button type="submit">Sign in</button></form></body></html>
""",
    )


def _document_security(app: FastAPI) -> None:
    """Declare the bearer token and the cookie in the OpenAPI schema of every gated path."""
    plain = app.openapi

    @functools.cache
    def openapi() -> dict[str, Any]:
        schema = plain()
        schema.setdefault("components", {})["securitySchemes"] = {
            "token": {"type": "http", "scheme": "bearer"},
            "session": {"type": "apiKey", "in": "cookie", "name": COOKIE},
        }
        for path, operations in schema.get("paths", {}).items():
            for operation in operations.values() if needs_key(path) else ():
                operation["security"] = [{"token": []}, {"session": []}]
                operation.setdefault("responses", {})["401"] = {
                    "description": "no accepted access token or session cookie"
                }
        return schema

    app.openapi = openapi  # type: ignore[method-assign]  # FastAPI's way to amend the schema
