"""GET /api/stages: the stages jobs run, in order, with their folders and one sentence each
from the pipeline's own docstrings; the job form lists them from here."""

from __future__ import annotations

import inspect
import sys

from fastapi.testclient import TestClient

from jobs_pipeline import TEST_PIPELINE, TEST_STAGES
from pipeline.matching.dense import MATCHERS
from pipeline.pipelines.stereo import STAGES
from server.api.app import create_app
from server.core.settings import Settings


def _docstrings(stage) -> str:
    """The stage's module and function docstrings, whitespace collapsed, without reST
    literal marks."""
    texts = (inspect.getdoc(sys.modules[stage.function.__module__]), inspect.getdoc(stage.function))
    return " ".join(" ".join(text.split()) for text in texts if text).replace("``", "")


def test_the_stages_are_the_pipelines_in_order_with_a_sentence_each(client: TestClient):
    answer = client.get("/api/stages")
    assert answer.status_code == 200
    stages = answer.json()
    assert [(s["name"], s["folder"]) for s in stages] == [(s.name, s.folder) for s in STAGES]
    for listed, stage in zip(stages, STAGES):
        sentence = listed["description"]
        assert sentence[0].isupper() and sentence.endswith(".") and "\n" not in sentence
        assert "DESIGN" not in sentence and "architecture.md" not in sentence
        assert "``" not in sentence
        assert sentence[1:-1].lower() in _docstrings(stage).lower(), (stage.name, sentence)
    assert stages[0]["description"].startswith("Check the crop windows")


def test_the_stages_follow_the_pipeline_the_jobs_run(settings: Settings):
    app = create_app(settings)
    app.state.job_pipeline = TEST_PIPELINE
    with TestClient(app) as api:
        stages = api.get("/api/stages").json()
    assert [s["name"] for s in stages] == [s.name for s in TEST_STAGES]
    assert stages[-1]["description"] == "The sum of the smoothed chip, as total.json figures."


def test_the_job_form_offers_every_dense_matcher(client: TestClient):
    stages = {s["name"]: s for s in client.get("/api/stages").json()}
    matcher = stages["stereo"]["parameters"]["properties"]["matcher"]
    assert matcher["enum"] == list(MATCHERS) and "mgm" in matcher["enum"]
