"""Access control: every API route of the application (found by walking ``app.routes``, so
routers added later are covered) answers 401 without a token and with a wrong one, and
serves with the right token as a header or as the login page's cookie; the health check,
the login page and the static front end stay reachable; token files; CORS; the refusal to
listen beyond loopback without a token."""
from __future__ import annotations

import hmac
import re
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from server.api import auth
from server.api.app import create_app
from server.api.auth import COOKIE, needs_key, session_value
from server.cli import build_parser, main, settings_from_args
from server.core.access import AccessConfigError, check_listen_host
from server.core.settings import Settings, SettingsError

TOKEN = "correct-horse-battery-staple-42"
OTHER = "second-token-for-the-lab-server"
WRONG = "not-the-token-at-all-0000000000"


def api_routes(app: FastAPI) -> list[tuple[str, str]]:
    """(method, path template) of every route under /api, from ``app.routes`` (FastAPI
    versions that nest included routers are walked through)."""
    try:
        from fastapi.routing import iter_route_contexts
    except ImportError:  # FastAPI before nested routers: the routes are flat
        routes = list(app.routes)
    else:
        routes = list(iter_route_contexts(app.routes))
    return sorted({(method, route.path) for route in routes
                   for method in (getattr(route, "methods", None) or ())
                   if (route.path or "").startswith("/api/") and method != "HEAD"})


def concrete(path: str) -> str:
    """A request path for a route template: every parameter becomes "1"."""
    return re.sub(r"\{[^}]+\}", "1", path)


@pytest.fixture
def gated(settings: Settings) -> Iterator[TestClient]:
    """The application with two access tokens configured."""
    with TestClient(create_app(replace(settings, api_tokens=(TOKEN, OTHER)))) as client:
        yield client


def _cookie_client(client: TestClient, token: str) -> None:
    answer = client.post("/login", data={"token": token, "next": "/"}, follow_redirects=False)
    assert answer.status_code == 303, answer.text


def test_the_walk_finds_every_router(gated: TestClient):
    prefixes = {path.split("/")[2] for _, path in api_routes(gated.app)}
    assert {"health", "products", "pairs", "jobs", "ingest", "reference-dtms"} <= prefixes
    assert ("DELETE", "/api/jobs/{job_id}") in api_routes(gated.app)


@pytest.mark.parametrize("credential", ["none", "wrong header", "wrong cookie", "malformed"])
def test_every_api_route_refuses_a_request_without_an_accepted_token(gated: TestClient,
                                                                     credential: str):
    headers = {"none": {}, "wrong header": {"Authorization": f"Bearer {WRONG}"},
               "wrong cookie": {"Cookie": f"{COOKIE}={session_value(WRONG)}"},
               "malformed": {"Authorization": TOKEN}}[credential]
    served = []
    for method, path in api_routes(gated.app):
        if path in auth.OPEN_PATHS:
            continue
        answer = gated.request(method, concrete(path), headers=headers)
        if answer.status_code != 401 or "Bearer" not in answer.headers["www-authenticate"]:
            served.append((method, path, answer.status_code))
        assert "/login" in answer.json()["detail"]
    assert served == []


@pytest.mark.parametrize("credential", ["header", "second token", "cookie"])
def test_every_api_route_serves_a_request_with_the_token(gated: TestClient, credential: str):
    headers = {"Authorization": f"Bearer {OTHER if credential == 'second token' else TOKEN}"}
    if credential == "cookie":
        _cookie_client(gated, TOKEN)
        headers = {}
    refused = []
    for method, path in api_routes(gated.app):
        answer = gated.request(method, concrete(path), headers=headers)
        if answer.status_code == 401 or answer.status_code >= 500:
            refused.append((method, path, answer.status_code, answer.text[:200]))
    assert refused == []


def test_health_login_page_and_front_end_need_no_token(gated: TestClient):
    assert gated.get("/api/health").json()["status"] == "ok"
    assert gated.get("/").status_code == 200
    page = gated.get("/login?next=/pairs")
    assert page.status_code == 200 and 'name="token"' in page.text
    assert 'value="/pairs"' in page.text
    assert gated.get("/openapi.json").json()["components"]["securitySchemes"]["token"] == {
        "type": "http", "scheme": "bearer"}


def test_login_sets_a_strict_http_only_cookie_that_is_not_the_token(gated: TestClient):
    refused = gated.post("/login", data={"token": WRONG}, follow_redirects=False)
    assert refused.status_code == 401 and "not accepted" in refused.text
    assert "set-cookie" not in refused.headers
    answer = gated.post("/login", data={"token": TOKEN, "next": "/api/products"},
                        follow_redirects=False)
    assert answer.status_code == 303 and answer.headers["location"] == "/api/products"
    cookie = answer.headers["set-cookie"]
    assert cookie.startswith(f"{COOKIE}={session_value(TOKEN)};")
    assert TOKEN not in cookie
    assert {"httponly", "samesite=strict", "path=/"} <= {
        part.strip().lower() for part in cookie.split(";")}
    assert gated.get("/api/products").status_code == 200
    assert gated.get("/logout", follow_redirects=False).headers["location"] == "/login"
    assert gated.get("/api/products").status_code == 401


@pytest.mark.parametrize("target", ["//evil.example/x", "https://evil.example/", "/\\evil",
                                    "javascript:alert(1)"])
def test_login_never_redirects_off_the_server(gated: TestClient, target: str):
    answer = gated.post("/login", data={"token": TOKEN, "next": target}, follow_redirects=False)
    assert answer.headers["location"] == "/"


def test_an_oversized_login_form_is_refused(gated: TestClient):
    answer = gated.post("/login", data={"token": "x" * (auth.MAX_LOGIN_BODY + 1)})
    assert answer.status_code == 413


def test_without_tokens_access_is_open_and_the_login_page_says_so(client: TestClient):
    assert client.get("/api/products").status_code == 200
    assert "needs no access token" in client.get("/login").text
    answer = client.post("/login", data={"token": ""}, follow_redirects=False)
    assert answer.status_code == 303 and "set-cookie" not in answer.headers


def test_tokens_are_compared_with_every_configured_token(monkeypatch: pytest.MonkeyPatch):
    keys = auth.AccessKeys.of([TOKEN, OTHER, "third-token-of-this-server"])
    calls = []
    compare = hmac.compare_digest
    monkeypatch.setattr(auth.hmac, "compare_digest",
                        lambda a, b: calls.append(1) or compare(a, b))
    for presented in (TOKEN, OTHER, WRONG, ""):
        calls.clear()
        assert keys.accepts_token(presented) == (presented in (TOKEN, OTHER))
        assert len(calls) == 3  # no early exit on a match


def test_api_path_spellings_are_all_gated():
    for path in ("/api/products", "/api//products", "/API/products", "/./api/products",
                 "/api/health/../jobs", "/api", "/api/health/"):
        assert needs_key(path), path
    for path in ("/api/health", "/login", "/", "/index.html", "/docs", "/apiary.html"):
        assert not needs_key(path), path


def test_token_file_comments_blank_lines_and_the_environment_token(tmp_path: Path):
    tokens = tmp_path / "tokens"
    tokens.write_text(f"# lab server tokens\n\n{OTHER}   # the group's\n  {TOKEN}\n")
    settings = Settings.from_env({"OHRC_API_TOKEN_FILE": str(tokens),
                                  "OHRC_API_TOKEN": "token-from-the-environment"},
                                 data_dir=tmp_path)
    assert settings.api_tokens == ("token-from-the-environment", OTHER, TOKEN)
    assert TOKEN not in repr(settings)


@pytest.mark.parametrize("content, message", [
    ("# nothing but comments\n\n", "holds no token"),
    ("short\n", "line 1: a token must be at least 16"),
    (f"{TOKEN}\nnon-ascii-tøken-value-xxxx\n", "line 2: a token must be"),
])
def test_bad_token_files_are_refused_naming_the_line(tmp_path: Path, content: str,
                                                     message: str):
    tokens = tmp_path / "tokens"
    tokens.write_text(content, encoding="utf-8")
    with pytest.raises(SettingsError, match=message):
        Settings.from_env({"OHRC_API_TOKEN_FILE": str(tokens)}, data_dir=tmp_path)


def test_a_missing_token_file_is_refused(tmp_path: Path):
    with pytest.raises(SettingsError, match="cannot read"):
        Settings.from_env({"OHRC_API_TOKEN_FILE": str(tmp_path / "absent")}, data_dir=tmp_path)


def test_serve_listens_on_loopback_by_default_and_refuses_other_hosts_without_a_token(
        tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch):
    for name in ("OHRC_API_TOKEN", "OHRC_API_TOKEN_FILE", "OHRC_HOST"):
        monkeypatch.delenv(name, raising=False)
    args = build_parser().parse_args(["serve", "--data-dir", str(tmp_path / "d")])
    assert settings_from_args(args).host == "127.0.0.1"
    for command in ("serve", "demo"):
        status = main([command, "--host", "0.0.0.0", "--data-dir", str(tmp_path / "d")])
        assert status == 2
        assert "refusing to listen on 0.0.0.0 without an access token" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()  # refused before anything was built or migrated


def test_which_hosts_need_a_token():
    for host in ("127.0.0.1", "127.8.9.10", "::1", "[::1]", "localhost"):
        check_listen_host(host, ())
    for host in ("0.0.0.0", "::", "192.168.1.20", "lab.example.org"):
        with pytest.raises(AccessConfigError, match="OHRC_API_TOKEN"):
            check_listen_host(host, ())
        check_listen_host(host, (TOKEN,))


def _preflight(client: TestClient, origin: str):
    return client.options("/api/products", headers={
        "Origin": origin, "Access-Control-Request-Method": "GET",
        "Access-Control-Request-Headers": "authorization"})


def test_cors_is_off_unless_configured(gated: TestClient):
    assert "access-control-allow-origin" not in _preflight(gated, "http://lab.example").headers
    answer = gated.get("/api/health", headers={"Origin": "http://lab.example"})
    assert "access-control-allow-origin" not in answer.headers


def test_cors_allows_exactly_the_configured_origins(settings: Settings):
    origins = Settings.from_env({"OHRC_CORS_ORIGINS": " http://viewer.lab:5173/ ,"
                                                      "https://dem.lab.example"}).cors_origins
    assert origins == ("http://viewer.lab:5173", "https://dem.lab.example")
    app = create_app(replace(settings, api_tokens=(TOKEN,), cors_origins=origins))
    with TestClient(app) as client:
        allowed = _preflight(client, "http://viewer.lab:5173")
        assert allowed.status_code == 200
        assert allowed.headers["access-control-allow-origin"] == "http://viewer.lab:5173"
        assert "authorization" in allowed.headers["access-control-allow-headers"].lower()
        assert "access-control-allow-origin" not in _preflight(client, "http://evil.example"
                                                               ).headers
        refused = client.get("/api/products", headers={"Origin": "https://dem.lab.example"})
        assert refused.status_code == 401  # CORS lets the browser read the 401, no more
        assert refused.headers["access-control-allow-origin"] == "https://dem.lab.example"


@pytest.mark.parametrize("value", ["*", "http://lab.example/path", "lab.example", "ftp://x"])
def test_cors_origins_must_be_origins(value: str):
    with pytest.raises(SettingsError, match="OHRC_CORS_ORIGINS"):
        Settings.from_env({"OHRC_CORS_ORIGINS": value})
