"""Access control of requests: access tokens for the API, a login page for browsers, CORS.
The access settings (tokens, origins, the host check) are read by ``server.core.access``.

- With no token configured every call is open (``ohrc serve`` then listens on loopback
  only: ``server.core.access.check_listen_host``).
- With tokens (``OHRC_API_TOKEN`` and/or ``OHRC_API_TOKEN_FILE``) every request under
  ``/api`` needs one, except ``OPEN_PATHS`` (the health
  check, for load balancers and container health checks). A client sends
  ``Authorization: Bearer <token>``; a browser signs in once at ``GET /login`` and then
  carries the session cookie ``COOKIE`` (HttpOnly, SameSite=Strict, Secure over HTTPS),
  whose value is an HMAC of the token, never the token itself; ``GET /logout`` drops it.
  The check is one ASGI middleware in front of every route, so routers added later are
  covered without a line of their own. Tokens and cookies are compared in constant time
  with every configured value (``hmac.compare_digest`` over SHA-256 digests, so neither
  the position nor the length of a match shows in the timing).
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
import posixpath
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Annotated, Any
from urllib.parse import parse_qs

from fastapi import APIRouter, FastAPI, Query, Request
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.datastructures import Headers
from starlette.requests import cookie_parser
from starlette.types import ASGIApp, Receive, Scope, Send

COOKIE = "ohrc_session"
COOKIE_MAX_AGE_S = 7 * 24 * 3600
OPEN_PATHS = frozenset({"/api/health"})
"""API paths answered without a token."""
MAX_LOGIN_BODY = 8192
_SESSION_CONTEXT = b"ohrc-dem-studio session v1"


def _digest(text: str) -> bytes:
    return hashlib.sha256(text.encode("utf-8", "surrogateescape")).digest()


def session_value(token: str) -> str:
    """The session cookie's value for ``token`` (hex HMAC-SHA256; reveals no token)."""
    return hmac.new(token.encode(), _SESSION_CONTEXT, hashlib.sha256).hexdigest()


@dataclass(frozen=True)
class AccessKeys:
    """Digests of the accepted tokens and session cookie values."""

    tokens: tuple[bytes, ...]
    cookies: tuple[bytes, ...]

    @classmethod
    def of(cls, tokens: Iterable[str]) -> AccessKeys:
        tokens = tuple(tokens)
        return cls(tuple(map(_digest, tokens)),
                   tuple(_digest(session_value(token)) for token in tokens))

    def accepts_token(self, presented: str) -> bool:
        """Whether ``presented`` is one of the tokens, compared with every one."""
        return _any_equal(_digest(presented), self.tokens)

    def accepts_cookie(self, presented: str) -> bool:
        """Whether ``presented`` is the session value of one of the tokens."""
        return _any_equal(_digest(presented), self.cookies)

    def allows(self, headers: Headers) -> bool:
        """Whether a request with these headers carries an accepted token or cookie."""
        scheme, _, credential = headers.get("authorization", "").partition(" ")
        if scheme.lower() == "bearer" and self.accepts_token(credential.strip()):
            return True
        cookie = cookie_parser(headers.get("cookie", "")).get(COOKIE)
        return bool(cookie) and self.accepts_cookie(cookie)


def _any_equal(given: bytes, accepted: Sequence[bytes]) -> bool:
    found = False
    for value in accepted:  # no early exit: the time does not depend on which one matched
        found |= hmac.compare_digest(given, value)
    return found


def needs_key(path: str) -> bool:
    """Whether a request path is an API path that needs a token (its spellings with
    repeated slashes, dot segments or capitals count as the API path they look like)."""
    spellings = {path, posixpath.normpath(re.sub(r"/+", "/", path) or "/")}
    return any((p.lower() == "/api" or p.lower().startswith("/api/")) and p not in OPEN_PATHS
               for p in spellings)


class AccessGate:
    """ASGI middleware answering 401 to API requests without an accepted token or cookie."""

    def __init__(self, app: ASGIApp, keys: AccessKeys) -> None:
        self.app, self.keys = app, keys

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if (scope["type"] not in ("http", "websocket") or not needs_key(scope["path"])
                or self.keys.allows(Headers(scope=scope))):
            await self.app(scope, receive, send)
            return
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008})
            return
        headers = Headers(scope=scope)
        given = "authorization" in headers or COOKIE in headers.get("cookie", "")
        detail = ("the access token is not accepted" if given else
                  "this server needs an access token") + (
            ": send 'Authorization: Bearer <token>', or sign in at /login")
        await JSONResponse({"detail": detail}, status_code=401,
                           headers={"WWW-Authenticate": "Bearer"})(scope, receive, send)


# --- the application ------------------------------------------------------------------


def install_access(app: FastAPI, tokens: Sequence[str], origins: Sequence[str]) -> None:
    """Add the login routes, the token gate (with tokens) and CORS (with origins) to
    ``app``; call before mounting the static files at ``/``."""
    keys = AccessKeys.of(tokens) if tokens else None
    app.include_router(login_router(keys))
    if keys is not None:
        app.add_middleware(AccessGate, keys=keys)
        _document_security(app)
    if origins:  # outermost: answers preflight requests, and adds its headers to 401s
        app.add_middleware(CORSMiddleware, allow_origins=list(origins), allow_credentials=True,
                           allow_methods=["GET", "POST", "PUT", "DELETE"],
                           allow_headers=["Authorization", "Content-Type", "Range"],
                           expose_headers=["Content-Range", "Accept-Ranges", "Content-Length"])


def login_router(keys: AccessKeys | None) -> APIRouter:
    """``GET /login`` (the form), ``POST /login`` (check, set the cookie, go on to the
    page asked for) and ``GET /logout``; with no keys, access is open and said so."""
    router = APIRouter(include_in_schema=False)

    @router.get("/login", response_class=HTMLResponse)
    def login_form(next_page: Annotated[str, Query(alias="next")] = "/") -> HTMLResponse:
        return _login_page(_local(next_page),
                           "" if keys else "This server needs no access token.")

    @router.post("/login")
    async def login(request: Request) -> Response:
        body = await _small_body(request)
        if body is None:
            return _login_page("/", "The form is too large.", 413)
        form = parse_qs(body.decode("utf-8", "replace"))
        token, target = form.get("token", [""])[0].strip(), _local(form.get("next", ["/"])[0])
        if keys is None:
            return RedirectResponse(target, status_code=303)
        if not keys.accepts_token(token):
            return _login_page(target, "This token is not accepted.", 401)
        response = RedirectResponse(target, status_code=303)
        response.set_cookie(COOKIE, session_value(token), max_age=COOKIE_MAX_AGE_S, path="/",
                            httponly=True, samesite="strict",
                            secure=request.url.scheme == "https")
        return response

    @router.get("/logout")
    def logout() -> Response:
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
    return HTMLResponse(status_code=status, headers={"Cache-Control": "no-store"}, content=f"""\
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
""")


def _document_security(app: FastAPI) -> None:
    """Declare the bearer token and the cookie in the OpenAPI schema of every gated path."""
    plain = app.openapi

    @functools.cache
    def openapi() -> dict[str, Any]:
        schema = plain()
        schema.setdefault("components", {})["securitySchemes"] = {
            "token": {"type": "http", "scheme": "bearer"},
            "session": {"type": "apiKey", "in": "cookie", "name": COOKIE}}
        for path, operations in schema.get("paths", {}).items():
            for operation in operations.values() if needs_key(path) else ():
                operation["security"] = [{"token": []}, {"session": []}]
                operation.setdefault("responses", {})["401"] = {
                    "description": "no accepted access token or session cookie"}
        return schema

    app.openapi = openapi
