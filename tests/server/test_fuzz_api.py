"""Fuzzing the HTTP API from its own OpenAPI schema with schemathesis: the application in
process on a real SQLite catalog holding the tiny synthetic archive, an access token
configured and sent, ``EXAMPLES`` valid and ``NEGATIVE_EXAMPLES`` invalid generated
requests per operation. No answer may be a server error, and every answer must match the
schema: its documented status codes, content type and body. The server-sent event stream
is left out (it streams until its job ends; ``test_jobs_api`` covers it)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import schemathesis
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.core.failures import FailureGroup
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from server.api.app import create_app
from server.catalog.ingest import ingest_paths
from server.core.db import make_engine, make_sessionmaker, upgrade_to_head
from server.core.settings import Settings, sqlite_url

EXAMPLES = 15
NEGATIVE_EXAMPLES = 5
FEWER = {"POST /api/pairs/rebuild": 4}
"""Operations whose every call is heavy (a full pair rebuild): fewer examples."""
TOKEN = "fuzzing-token-0123456789abcdef"
CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]


@pytest.fixture(scope="module")
def fuzzed_app(tmp_path_factory: pytest.TempPathFactory, tiny_archive: Path) -> FastAPI:
    """The application over a catalog of the tiny archive (also its archive root)."""
    data_dir = tmp_path_factory.mktemp("fuzz") / "data"
    data_dir.mkdir()
    settings = Settings(
        data_dir=data_dir,
        database_url=sqlite_url(data_dir / "catalog.sqlite"),
        archive_roots=(tiny_archive,),
        api_tokens=(TOKEN,),
    )
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    with make_sessionmaker(engine)() as session:
        assert not ingest_paths(session, [tiny_archive], [tiny_archive]).errors
    engine.dispose()
    return create_app(settings)


def _fuzz(operation, mode: GenerationMode, examples: int) -> None:
    """Send ``examples`` generated requests to one operation and check each answer."""

    @given(case=operation.as_strategy(mode))
    @settings(
        max_examples=examples,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    def run(case) -> None:
        case.call_and_validate(headers={"Authorization": f"Bearer {TOKEN}"}, checks=CHECKS)

    run()


def test_every_operation_answers_within_its_schema(fuzzed_app: FastAPI):
    schema = schemathesis.openapi.from_asgi("/openapi.json", fuzzed_app).exclude(
        path_regex=r"/events$"
    )
    failures, count = [], 0
    for result in schema.get_all_operations():
        operation = result.ok()
        count += 1
        for mode, examples in (
            (GenerationMode.POSITIVE, FEWER.get(operation.label, EXAMPLES)),
            (GenerationMode.NEGATIVE, NEGATIVE_EXAMPLES),
        ):
            try:
                _fuzz(operation, mode, examples)
            except Unsatisfiable:  # nothing to make invalid: no parameters, no body
                continue
            except (Exception, FailureGroup) as exc:  # report every operation's failures
                failures.append(f"{operation.label} ({mode.value}): {exc}")
    assert count >= 20, "the schema lost its operations"
    assert not failures, "\n\n".join(failures)


def test_ids_past_64_bits_are_refused_on_either_database(job_settings: Settings):
    """What the fuzzing found: an id too large for the database's integers was a server
    error (SQLite: OverflowError; PostgreSQL: a DataError); now a 422 that says so."""
    with TestClient(create_app(job_settings)) as api:
        for path in (f"/api/pairs/{2**70}", f"/api/jobs?pair_id={2**70}", f"/api/pairs/{2**40}"):
            answer = api.get(path)
            assert answer.status_code in (404, 422), (path, answer.text)
            if answer.status_code == 422:
                assert "out of the range the catalog stores" in answer.json()["detail"]
        assert api.get(f"/api/pairs/{2**70}").status_code == 422


def _raw(client: TestClient, method: str, path: str, body: str):
    """Send ``body`` as it is written (JSON with NaN or Infinity, which httpx would not
    write), with the token."""
    return client.request(
        method,
        path,
        content=body.encode(),
        headers={"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"},
    )


NON_FINITE = [
    (
        "POST",
        "/api/jobs",
        '{"pair_id": 1, "left_window": [NaN, 0, 10, 10]}',
        ["body", "left_window", 0],
    ),
    ("POST", "/api/jobs", '{"pair_id": NaN, "left_window": [0, 0, 10, 10]}', ["body", "pair_id"]),
    ("POST", "/api/jobs", '{"pair_id": 1e400, "left_window": [0, 0, 10, 10]}', ["body", "pair_id"]),
    (
        "POST",
        "/api/jobs",
        '{"pair_id": 1, "left_window": [0, 0, 10, 10], "reference_dtm": Infinity}',
        ["body", "reference_dtm"],
    ),
    (
        "POST",
        "/api/jobs",
        '{"pair_id": 1, "left_window": [0, 0, 10, 10], "parameters": {"posting_m": -Infinity}}',
        ["body", "parameters", "posting_m"],
    ),
    (
        "POST",
        "/api/jobs/estimate",
        '{"left_window": [0, 0, 10, 10], "posting_m": NaN}',
        ["body", "posting_m"],
    ),
    ("PUT", "/api/pairs/criteria", '{"b_over_h_min": NaN}', ["body", "b_over_h_min"]),
    ("PUT", "/api/pairs/criteria", '{"max_time_gap_days": 1e400}', ["body", "max_time_gap_days"]),
    (
        "POST",
        "/api/pairs/1/rois",
        '{"name": "r", "left_window": [0, 0, 1e999, 10]}',
        ["body", "left_window", 2],
    ),
    (
        "POST",
        "/api/mosaics",
        '{"name": "m", "dems": ["dtm:1"], "posting_m": Infinity}',
        ["body", "posting_m"],
    ),
    (
        "POST",
        "/api/mosaics",
        '{"name": "m", "dems": ["dtm:1"], "reference_dtm": NaN}',
        ["body", "reference_dtm"],
    ),
    (
        "POST",
        "/api/dems/dtm:1/profile",
        '{"line": [[0, 0], [1, 1]], "spacing_m": NaN}',
        ["body", "spacing_m"],
    ),
    (
        "POST",
        "/api/dems/dtm:1/profile",
        '{"lonlat": [[0, Infinity], [1, 1]]}',
        ["body", "lonlat", 0, 1],
    ),
]


@pytest.mark.parametrize(
    "method, path, body, loc",
    NON_FINITE,
    ids=[f"{m} {p} {'.'.join(map(str, loc[1:]))}" for m, p, _, loc in NON_FINITE],
)
def test_numbers_that_are_not_finite_are_refused_naming_the_field(
    fuzzed_app: FastAPI, method: str, path: str, body: str, loc: list
):
    """NaN, Infinity and 1e400 (an infinity to Python's parser) in any field: a 422 naming
    the field (the error answer itself used to fail: JSON holds no NaN)."""
    with TestClient(fuzzed_app) as client:
        answer = _raw(client, method, path, body)
    assert answer.status_code == 422, answer.text
    [error] = answer.json()["detail"]
    assert error["loc"] == loc and "finite" in error["msg"]


def test_latitudes_beyond_the_poles_are_refused(fuzzed_app: FastAPI):
    with TestClient(fuzzed_app) as client:
        for path in ("/api/dems/dtm:1/profile", "/api/dems/dtm:1/profiles"):
            body = {"lonlat": [[0, 95], [1, -95]], "name": "beyond"}
            if path.endswith("profile"):
                body.pop("name")
            answer = client.post(path, json=body, headers={"Authorization": f"Bearer {TOKEN}"})
            assert answer.status_code == 422, (path, answer.text)
            locs = [error["loc"] for error in answer.json()["detail"]]
            assert locs == [["body", "lonlat", 0, 1], ["body", "lonlat", 1, 1]], locs


@pytest.mark.parametrize(
    "path",
    [
        "/api/dems/mosaic:" + "a" * 4096,
        "/api/dems/mosaic:" + "a" * 256,
        "/api/dems/job:" + "a" * 4096 + ":grid",
        "/api/dems/dtm:" + "9" * 290,
        "/api/dems/" + "x" * 4000 + "/tiles",
        "/api/products/" + "p" * 4096,
        "/api/products/" + "p" * 4096 + "/tiles/0/0/0.png",
        "/api/jobs/" + "j" * 4096,
        "/api/jobs/" + "j" * 4096 + "/log",
        "/api/pairs/" + "9" * 4000,
    ],
)
def test_over_long_ids_are_not_found_or_refused(fuzzed_app: FastAPI, path: str):
    """An id of thousands of characters (a file name too long for the file system) names
    nothing: 404 or 422, in a short answer."""
    with TestClient(fuzzed_app) as client:
        answer = client.get(path, headers={"Authorization": f"Bearer {TOKEN}"})
    assert answer.status_code in (404, 422), answer.text[:300]
    assert len(answer.content) < 2000


# --- limits (server.core.limits) ------------------------------------------------------------


def test_a_422_answer_is_small_and_never_echoes_the_input(fuzzed_app: FastAPI):
    """FastAPI's 422 repeats each wrong value (``input``): a 1 MB field came back whole."""
    marker = "ECHO-" * 150_000  # 750 kB
    headers = {"Authorization": f"Bearer {TOKEN}"}
    with TestClient(fuzzed_app) as client:
        for method, path, body in (
            ("POST", "/api/jobs", {"left": marker, "right": "x", "left_window": [0]}),
            ("POST", "/api/jobs", {"pair_id": marker, "left_window": [marker] * 4}),
            ("POST", "/api/ingest", {"paths": [marker[:5000]] * 10}),
            ("POST", "/api/dems/dtm:1/profile", {"line": [[marker, 0]] * 5000}),
            ("PUT", "/api/pairs/criteria", {"b_over_h_min": marker[:60000]}),
        ):
            answer = client.request(method, path, json=body, headers=headers)
            assert answer.status_code in (400, 413, 422), (path, answer.status_code)
            assert len(answer.content) < 8000, (path, len(answer.content))
            assert "ECHO-ECHO" not in answer.text
            if answer.status_code == 422:
                assert all("input" not in error for error in answer.json()["detail"])


def test_lists_are_bounded(
    fuzzed_app: FastAPI, tiny_archive: Path, monkeypatch: pytest.MonkeyPatch
):
    headers = {"Authorization": f"Bearer {TOKEN}"}
    with TestClient(fuzzed_app) as client:
        many = client.post("/api/ingest", json={"paths": [str(tiny_archive)] * 65}, headers=headers)
        assert many.status_code == 422 and "at most 64" in many.text
        dems = client.post(
            "/api/mosaics", json={"name": "m", "dems": ["dtm:1"] * 33}, headers=headers
        )
        assert dems.status_code == 422 and dems.json()["detail"][0]["loc"] == ["body", "dems"]
        line = client.post(
            "/api/dems/dtm:1/profile", json={"line": [[0, 0]] * 10_001}, headers=headers
        )
        assert line.status_code == 422 and line.json()["detail"][0]["loc"] == ["body", "line"]
        transects = {"type": "LineString", "coordinates": [[30.0, -60.0]] * 10_001}
        job = client.post(
            "/api/jobs",
            headers=headers,
            json={
                "pair_id": 1,
                "left_window": [0, 0, 10, 10],
                "parameters": {"transects": transects},
            },
        )
        assert job.status_code == 422, job.text
        assert job.json()["detail"][0]["loc"] == ["body", "parameters", "transects"]
        assert "at most 20,000" in job.text
        monkeypatch.setattr("server.api.routers.ingest.MAX_INGEST_FILES", 2)
        report = client.post(
            "/api/ingest", json={"paths": [str(tiny_archive)]}, headers=headers
        ).json()
        assert [line["status"] for line in report["lines"]][-1] == "skipped"
        assert "at most 2 files" in report["lines"][-1]["message"]
        assert sum(line["kind"] in ("label", "dtm") for line in report["lines"]) == 2


def test_bodies_past_their_routes_limit_are_refused(fuzzed_app: FastAPI):
    headers = {"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"}
    padding = json.dumps({"paths": ["/x" * 40_000]}).encode()  # 80 kB: more than 64 kB
    with TestClient(fuzzed_app) as client:
        for path, body in (
            ("/api/ingest", padding),
            ("/api/pairs/criteria", padding),
            ("/api/jobs", b" " * (1024 * 1024 + 1)),
        ):
            method = "PUT" if "criteria" in path else "POST"
            answer = client.request(method, path, content=body, headers=headers)
            assert answer.status_code == 413, (path, answer.text)
            assert "larger than this route takes" in answer.json()["detail"]

            def chunks(data: bytes = body):  # no Content-Length: chunked transfer
                yield from (data[i : i + 8192] for i in range(0, len(data), 8192))

            assert (
                client.request(method, path, content=chunks(), headers=headers).status_code == 413
            )
        fits = client.post("/api/jobs", content=b" " * 900_000 + b"{}", headers=headers)
        assert fits.status_code == 422  # read: a job body may be 1 MB
