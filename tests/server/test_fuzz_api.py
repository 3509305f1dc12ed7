"""Fuzzing the HTTP API from its own OpenAPI schema with schemathesis: the application in
process on a real SQLite catalog holding the tiny synthetic archive, an access token
configured and sent, ``EXAMPLES`` valid and ``NEGATIVE_EXAMPLES`` invalid generated
requests per operation. No answer may be a server error, and every answer must match the
schema: its documented status codes, content type and body. The server-sent event stream is left out (it streams
until its job ends; ``test_jobs_api`` covers it)."""
from __future__ import annotations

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
from schemathesis.specs.openapi.checks import (content_type_conformance,
                                               response_schema_conformance,
                                               status_code_conformance)

from server.api.app import create_app
from server.catalog.ingest import ingest_paths
from server.core.db import make_engine, make_sessionmaker, upgrade_to_head
from server.core.settings import Settings, sqlite_url

EXAMPLES = 15
NEGATIVE_EXAMPLES = 5
FEWER = {"POST /api/pairs/rebuild": 4}
"""Operations whose every call is heavy (a full pair rebuild): fewer examples."""
TOKEN = "fuzzing-token-0123456789abcdef"
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance,
          response_schema_conformance]


@pytest.fixture(scope="module")
def fuzzed_app(tmp_path_factory: pytest.TempPathFactory, tiny_archive: Path) -> FastAPI:
    """The application over a catalog of the tiny archive (also its archive root)."""
    data_dir = tmp_path_factory.mktemp("fuzz") / "data"
    data_dir.mkdir()
    settings = Settings(data_dir=data_dir, database_url=sqlite_url(data_dir / "catalog.sqlite"),
                        archive_roots=(tiny_archive,), api_tokens=(TOKEN,))
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    with make_sessionmaker(engine)() as session:
        assert not ingest_paths(session, [tiny_archive], [tiny_archive]).errors
    engine.dispose()
    return create_app(settings)


def _fuzz(operation, mode: GenerationMode, examples: int) -> None:
    """Send ``examples`` generated requests to one operation and check each answer."""

    @given(case=operation.as_strategy(mode))
    @settings(max_examples=examples, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    def run(case) -> None:
        case.call_and_validate(headers={"Authorization": f"Bearer {TOKEN}"}, checks=CHECKS)

    run()


def test_every_operation_answers_within_its_schema(fuzzed_app: FastAPI):
    schema = schemathesis.openapi.from_asgi("/openapi.json", fuzzed_app).exclude(
        path_regex=r"/events$")
    failures, count = [], 0
    for result in schema.get_all_operations():
        operation = result.ok()
        count += 1
        for mode, examples in ((GenerationMode.POSITIVE, FEWER.get(operation.label, EXAMPLES)),
                               (GenerationMode.NEGATIVE, NEGATIVE_EXAMPLES)):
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
        for path in (f"/api/pairs/{2 ** 70}", f"/api/jobs?pair_id={2 ** 70}",
                     f"/api/pairs/{2 ** 40}"):
            answer = api.get(path)
            assert answer.status_code in (404, 422), (path, answer.text)
            if answer.status_code == 422:
                assert "out of the range the catalog stores" in answer.json()["detail"]
        assert api.get(f"/api/pairs/{2 ** 70}").status_code == 422
