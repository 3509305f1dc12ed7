"""Access control: every API route of the application (found by walking ``app.routes``, so
routers added later are covered) answers 401 without a token and with a wrong one, and
serves with the right token as a header or as the login page's cookie; the health check,
the login page and the static front end stay reachable; token files; CORS; the refusal to
listen beyond loopback without a token."""

from __future__ import annotations

import asyncio
import hmac
import os
import re
import signal
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from server.api import auth
from server.api.app import create_app
from server.api.auth import COOKIE, needs_key
from server.cli import build_parser, main, settings_from_args
from server.core.access import AccessConfigError, check_listen_host
from server.core.settings import Settings, SettingsError

TOKEN = "correct-horse-battery-staple-42"
OTHER = "second-token-for-the-lab-server"
WRONG = "not-the-token-at-all-0000000000"
FORGED_COOKIE = "v1.c29tZS1zZXNzaW9uLWlk.1700000000.bm90LXRoZS1zaWduYXR1cmU"


def api_routes(app: FastAPI) -> list[tuple[str, str]]:
    """(method, path template) of every route under /api, from ``app.routes`` (FastAPI
    versions that nest included routers are walked through)."""
    try:
        from fastapi.routing import iter_route_contexts
    except ImportError:  # FastAPI before nested routers: the routes are flat
        routes = list(app.routes)
    else:
        routes = list(iter_route_contexts(app.routes))
    return sorted(
        {
            (method, route.path)
            for route in routes
            for method in (getattr(route, "methods", None) or ())
            if (route.path or "").startswith("/api/") and method != "HEAD"
        }
    )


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
def test_every_api_route_refuses_a_request_without_an_accepted_token(
    gated: TestClient, credential: str
):
    headers = {
        "none": {},
        "wrong header": {"Authorization": f"Bearer {WRONG}"},
        "wrong cookie": {"Cookie": f"{COOKIE}={FORGED_COOKIE}"},
        "malformed": {"Authorization": TOKEN},
    }[credential]
    served = []
    for method, path in api_routes(gated.app):
        if path in auth.OPEN_PATHS:
            continue
        gated.app.state.access.throttle.forget()  # the throttle has its own tests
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
        "type": "http",
        "scheme": "bearer",
    }


def test_login_sets_a_strict_http_only_cookie_that_is_not_the_token(gated: TestClient):
    refused = gated.post("/login", data={"token": WRONG}, follow_redirects=False)
    assert refused.status_code == 401 and "not accepted" in refused.text
    assert "set-cookie" not in refused.headers
    answer = gated.post(
        "/login", data={"token": TOKEN, "next": "/api/products"}, follow_redirects=False
    )
    assert answer.status_code == 303 and answer.headers["location"] == "/api/products"
    cookie = answer.headers["set-cookie"]
    assert cookie.startswith(f"{COOKIE}=v1.") and TOKEN not in cookie
    assert f"max-age={7 * 86400}" in cookie.lower()
    assert {"httponly", "samesite=strict", "path=/"} <= {
        part.strip().lower() for part in cookie.split(";")
    }
    assert gated.get("/api/products").status_code == 200
    assert gated.get("/logout", follow_redirects=False).headers["location"] == "/login"
    assert gated.get("/api/products").status_code == 401


@pytest.mark.parametrize(
    "target", ["//evil.example/x", "https://evil.example/", "/\\evil", "javascript:alert(1)"]
)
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
    monkeypatch.setattr(auth.hmac, "compare_digest", lambda a, b: calls.append(1) or compare(a, b))
    for presented in (TOKEN, OTHER, WRONG, ""):
        calls.clear()
        assert keys.accepts_token(presented) == (presented in (TOKEN, OTHER))
        assert len(calls) == 3  # no early exit on a match


def test_api_path_spellings_are_all_gated():
    for path in (
        "/api/products",
        "/api//products",
        "/API/products",
        "/./api/products",
        "/api/health/../jobs",
        "/api",
        "/api/health/",
    ):
        assert needs_key(path), path
    for path in ("/api/health", "/login", "/", "/index.html", "/docs", "/apiary.html"):
        assert not needs_key(path), path


def test_token_file_comments_blank_lines_and_the_environment_token(tmp_path: Path):
    tokens = tmp_path / "tokens"
    tokens.write_text(f"# lab server tokens\n\n{OTHER}   # the group's\n  {TOKEN}\n")
    settings = Settings.from_env(
        {"OHRC_API_TOKEN_FILE": str(tokens), "OHRC_API_TOKEN": "token-from-the-environment"},
        data_dir=tmp_path,
    )
    assert settings.api_tokens == ("token-from-the-environment", OTHER, TOKEN)
    assert TOKEN not in repr(settings)


@pytest.mark.parametrize(
    "content, message",
    [
        ("# nothing but comments\n\n", "holds no token"),
        ("short\n", "line 1: a token must be at least 16"),
        (f"{TOKEN}\nnon-ascii-tøken-value-xxxx\n", "line 2: a token must be"),
    ],
)
def test_bad_token_files_are_refused_naming_the_line(tmp_path: Path, content: str, message: str):
    tokens = tmp_path / "tokens"
    tokens.write_text(content, encoding="utf-8")
    with pytest.raises(SettingsError, match=message):
        Settings.from_env({"OHRC_API_TOKEN_FILE": str(tokens)}, data_dir=tmp_path)


def test_a_missing_token_file_is_refused(tmp_path: Path):
    with pytest.raises(SettingsError, match="cannot read"):
        Settings.from_env({"OHRC_API_TOKEN_FILE": str(tmp_path / "absent")}, data_dir=tmp_path)


def test_serve_listens_on_loopback_by_default_and_refuses_other_hosts_without_a_token(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
):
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
    return client.options(
        "/api/products",
        headers={
            "Origin": origin,
            "Access-Control-Request-Method": "GET",
            "Access-Control-Request-Headers": "authorization",
        },
    )


def test_cors_is_off_unless_configured(gated: TestClient):
    assert "access-control-allow-origin" not in _preflight(gated, "http://lab.example").headers
    answer = gated.get("/api/health", headers={"Origin": "http://lab.example"})
    assert "access-control-allow-origin" not in answer.headers


def test_cors_allows_exactly_the_configured_origins(settings: Settings):
    origins = Settings.from_env(
        {"OHRC_CORS_ORIGINS": " http://viewer.lab:5173/ ,https://dem.lab.example"}
    ).cors_origins
    assert origins == ("http://viewer.lab:5173", "https://dem.lab.example")
    app = create_app(replace(settings, api_tokens=(TOKEN,), cors_origins=origins))
    with TestClient(app) as client:
        allowed = _preflight(client, "http://viewer.lab:5173")
        assert allowed.status_code == 200
        assert allowed.headers["access-control-allow-origin"] == "http://viewer.lab:5173"
        assert "authorization" in allowed.headers["access-control-allow-headers"].lower()
        assert (
            "access-control-allow-origin" not in _preflight(client, "http://evil.example").headers
        )
        refused = client.get("/api/products", headers={"Origin": "https://dem.lab.example"})
        assert refused.status_code == 401  # CORS lets the browser read the 401, no more
        assert refused.headers["access-control-allow-origin"] == "https://dem.lab.example"


@pytest.mark.parametrize("value", ["*", "http://lab.example/path", "lab.example", "ftp://x"])
def test_cors_origins_must_be_origins(value: str):
    with pytest.raises(SettingsError, match="OHRC_CORS_ORIGINS"):
        Settings.from_env({"OHRC_CORS_ORIGINS": value})


# --- sessions (server.api.sessions) --------------------------------------------------------


class Clock:
    """A clock the test moves by hand."""

    def __init__(self, now: float = 1_800_000_000.0) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


def _signed_in(client: TestClient, token: str = TOKEN) -> str:
    """Sign in; the session cookie's value (the client keeps it too)."""
    answer = client.post("/login", data={"token": token}, follow_redirects=False)
    assert answer.status_code == 303, answer.text
    return answer.cookies[COOKIE]


def _with_cookie(client: TestClient, value: str, path: str = "/api/products") -> int:
    client.cookies.clear()
    return client.get(path, headers={"Cookie": f"{COOKIE}={value}"}).status_code


def test_each_sign_in_is_a_new_session_that_reveals_no_token(gated: TestClient):
    first, second = _signed_in(gated), _signed_in(gated)
    assert first != second and first.startswith("v1.") and second.startswith("v1.")
    for value in (first, second):
        assert (
            TOKEN not in value and hmac.new(TOKEN.encode(), b"", "sha256").hexdigest() not in value
        )
        assert _with_cookie(gated, value) == 200


def test_an_expired_session_is_refused(gated: TestClient):
    clock = Clock()
    gated.app.state.access.sessions.clock = clock
    cookie = _signed_in(gated)
    clock.now += 7 * 86400 - 60
    assert _with_cookie(gated, cookie) == 200
    clock.now += 120  # past the 7 days
    answer = gated.get("/api/products", headers={"Cookie": f"{COOKIE}={cookie}"})
    assert answer.status_code == 401 and "session has ended" in answer.json()["detail"]


def test_a_signed_out_session_is_refused_even_when_its_cookie_is_kept(gated: TestClient):
    cookie = _signed_in(gated)
    assert gated.get("/logout", follow_redirects=False).status_code == 303
    assert _with_cookie(gated, cookie) == 401  # a copy of the cookie kept elsewhere
    assert _with_cookie(gated, _signed_in(gated)) == 200


def test_forged_and_old_style_cookies_are_refused(gated: TestClient, settings: Settings):
    cookie = _signed_in(gated)
    body, signature = cookie.rsplit(".", 1)
    version, session_id, issued = body.split(".")
    forgeries = [
        f"{body}.{signature[:-1]}{'A' if signature[-1] != 'A' else 'B'}",  # signature changed
        f"{version}.{session_id}.{int(issued) + 86400 * 30}.{signature}",  # issue time moved
        hmac.new(TOKEN.encode(), b"ohrc-dem-studio session v1", "sha256").hexdigest(),
        "",
        "v1...",
        "v1.x.y.z",
        "x" * 500,
        FORGED_COOKIE,
    ]
    for forged in forgeries:
        gated.app.state.access.throttle.forget()
        assert _with_cookie(gated, forged) == 401, forged
    with TestClient(create_app(replace(settings, api_tokens=(TOKEN,)))) as other_server:
        assert _with_cookie(other_server, cookie) == 401  # another process's key
    assert _with_cookie(gated, cookie) == 200


def test_removing_a_token_ends_its_sessions(gated: TestClient):
    mine, theirs = _signed_in(gated, TOKEN), _signed_in(gated, OTHER)
    gated.app.state.access.set_tokens([TOKEN])  # what SIGHUP does with the edited file
    assert _with_cookie(gated, mine) == 200
    assert _with_cookie(gated, theirs) == 401
    gated.cookies.clear()
    assert (
        gated.get("/api/products", headers={"Authorization": f"Bearer {OTHER}"}).status_code == 401
    )


def test_the_session_lifetime_is_configurable(settings: Settings, tmp_path: Path):
    assert Settings.from_env({}, data_dir=tmp_path).session_max_age_s == 7 * 86400
    half = Settings.from_env({"OHRC_SESSION_DAYS": "0.5"}, data_dir=tmp_path)
    assert half.session_max_age_s == 43200
    for bad in ("0", "-1", "nan", "inf", "week"):
        with pytest.raises(SettingsError, match="OHRC_SESSION_DAYS"):
            Settings.from_env({"OHRC_SESSION_DAYS": bad}, data_dir=tmp_path)
    app = create_app(replace(settings, api_tokens=(TOKEN,), session_max_age_s=43200))
    with TestClient(app) as client:
        answer = client.post("/login", data={"token": TOKEN}, follow_redirects=False)
        assert "max-age=43200" in answer.headers["set-cookie"].lower()


# --- throttling (server.api.throttle) ------------------------------------------------------


def _throttle_clock(client: TestClient) -> Clock:
    clock = Clock(1000.0)
    client.app.state.access.throttle.clock = clock
    return clock


def test_wrong_sign_ins_are_throttled_with_exponential_back_off(
    gated: TestClient, caplog: pytest.LogCaptureFixture
):
    clock = _throttle_clock(gated)
    statuses, waits = [], []
    with caplog.at_level("WARNING", logger="ohrc.throttle"):
        for _ in range(300):
            answer = gated.post("/login", data={"token": WRONG}, follow_redirects=False)
            statuses.append(answer.status_code)
            if answer.status_code == 429:
                waits.append(int(answer.headers["retry-after"]))
    assert statuses[:6] == [401] * 6 and set(statuses[6:]) == {429}
    assert "set-cookie" not in answer.headers and "try again in 1 s" in answer.text
    assert "sign-in token refused 6 times from testclient" in caplog.text
    backoff = []
    for _ in range(5):  # each further failure, once the wait is over, doubles the wait
        clock.now += 1000
        assert gated.post("/login", data={"token": WRONG}).status_code == 401
        refused = gated.post("/login", data={"token": TOKEN}, follow_redirects=False)
        assert refused.status_code == 429  # locked out: not even a right token is checked
        backoff.append(int(refused.headers["retry-after"]))
    assert backoff == [2, 4, 8, 16, 32]
    clock.now += 1000
    assert gated.post("/login", data={"token": TOKEN}, follow_redirects=False).status_code == 303
    assert gated.post("/login", data={"token": WRONG}).status_code == 401  # forgiven


def test_wrong_bearer_tokens_are_throttled_but_signed_in_browsers_are_not(gated: TestClient):
    _throttle_clock(gated)
    cookie = _signed_in(gated)
    gated.cookies.clear()
    statuses = [
        gated.get("/api/products", headers={"Authorization": f"Bearer {WRONG}-{n}"}).status_code
        for n in range(300)
    ]
    assert statuses[:6] == [401] * 6 and set(statuses[6:]) == {429}
    locked = gated.get("/api/products", headers={"Authorization": f"Bearer {TOKEN}"})
    assert locked.status_code == 429 and int(locked.headers["retry-after"]) >= 1
    assert (
        gated.get("/api/products", headers={"Cookie": f"{COOKIE}={cookie}"}).status_code == 200
    )  # a live session is not a guess
    assert gated.get("/api/health").status_code == 200


def test_forged_cookies_count_as_failures(gated: TestClient):
    _throttle_clock(gated)
    statuses = [_with_cookie(gated, f"{FORGED_COOKIE}{n}") for n in range(20)]
    assert statuses[:6] == [401] * 6 and set(statuses[6:]) == {429}


def test_the_throttle_forgets_and_bounds_its_memory():
    clock = Clock(0.0)
    throttle = auth.Throttle(free=2, base_s=1, max_s=5, forget_s=100, clock=clock, capacity=3)
    assert [throttle.failed("a") for _ in range(6)] == [0, 0, 1, 2, 4, 5]
    assert throttle.wait("a") == 5 and throttle.wait("b") == 0
    clock.now += 101
    assert throttle.wait("a") == 0 and throttle.failed("a") == 0  # forgotten
    for address in ("b", "c", "d", "e"):
        throttle.failed(address)
    assert len(throttle._records) == 3


def test_sighup_reloads_the_tokens_and_ends_the_removed_ones_sessions(tmp_path: Path):
    tokens = tmp_path / "tokens"
    tokens.write_text(f"{TOKEN}\n{OTHER}\n")
    env = {"OHRC_API_TOKEN_FILE": str(tokens)}
    access = auth.Access(auth.access_tokens(env))
    theirs = access.sessions.start(access.keys.match(OTHER))

    async def hang_up() -> None:
        assert auth.reload_tokens_on_hangup(access, env)
        try:
            tokens.write_text("# one line removed\n" + f"{TOKEN}\n")
            os.kill(os.getpid(), signal.SIGHUP)
            for _ in range(100):
                await asyncio.sleep(0.01)
                if not access.keys.accepts_token(OTHER):
                    break
            tokens.write_text("# nothing left\n")  # refused: the tokens in force are kept
            os.kill(os.getpid(), signal.SIGHUP)
            await asyncio.sleep(0.05)
        finally:
            asyncio.get_running_loop().remove_signal_handler(signal.SIGHUP)

    asyncio.run(hang_up())
    assert access.keys.accepts_token(TOKEN) and not access.keys.accepts_token(OTHER)
    assert access.sessions.check(theirs, access.keys.tokens) is auth.Verdict.ENDED
