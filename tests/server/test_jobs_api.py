"""The job API over an application with its embedded worker (running the test pipeline):
submit, detail, list, events, log, artifacts with ranges, failure and retry, cancel, and
the requests rejected before anything is queued."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session

from jobs_pipeline import TEST_PIPELINE, runs
from jobs_support import WINDOW, api_state, product_ids, wait_for
from server.api.app import create_app
from server.core.models import Pair, ReferenceDtm
from server.core.settings import Settings
from server.jobs.files import job_folder


def _app(settings: Settings, worker: bool) -> TestClient:
    app = create_app(settings, worker=worker)
    app.state.job_pipeline = TEST_PIPELINE
    return TestClient(app)


@pytest.fixture
def api(job_settings: Settings, catalog: Session) -> Iterator[TestClient]:
    """The application with its embedded worker, on the catalogued tiny archive."""
    with _app(job_settings, worker=True) as client:
        yield client


@pytest.fixture
def idle_api(job_settings: Settings, catalog: Session) -> Iterator[TestClient]:
    """The application without a worker: submitted jobs stay queued."""
    with _app(job_settings, worker=False) as client:
        yield client


def _request(session: Session, **changes) -> dict:
    left, right = product_ids(session)[:2]
    return {"left": left, "right": right, "left_window": WINDOW, **changes}


def test_a_job_runs_and_shows_stages_figures_log_and_artifacts(api: TestClient, catalog: Session):
    answer = api.post("/api/jobs", json=_request(catalog, parameters={"band_rows": 64}))
    assert answer.status_code == 201, answer.text
    job_id = answer.json()["id"]
    job = api_state(api, job_id, ("succeeded",))
    assert job["progress"] == 1.0 and job["attempts"] == 1 and job["error_message"] is None
    assert [(s["name"], s["state"], s["fraction"]) for s in job["stages"]] == [
        ("read", "done", 1.0),
        ("smooth", "done", 1.0),
        ("total", "done", 1.0),
    ]
    assert job["stages"][1]["figures"] == {"bands": 5, "dask": False}
    assert job["stages"][0]["seconds"] >= 0 and job["spec"]["band_rows"] == 64
    runs_file = (job_folder(api.app.state.settings.data_dir, job_id) / "runs.txt").read_text()
    assert {int(line.split()[2]) for line in runs_file.splitlines()} == {10}  # OHRC_JOB_NICE

    log = api.get(f"/api/jobs/{job_id}/log").text
    assert "stage smooth: done" in log and "job succeeded" in log
    artifacts = {a["path"]: a for a in api.get(f"/api/jobs/{job_id}/artifacts").json()}
    assert {
        "job.json",
        "log.txt",
        "10-read/chip.npy",
        "20-smooth/smooth.npy",
        "30-total/done.json",
    } <= set(artifacts)
    smooth = artifacts["20-smooth/smooth.npy"]
    whole = api.get(smooth["url"])
    assert whole.status_code == 200 and len(whole.content) == smooth["size"]
    part = api.get(smooth["url"], headers={"Range": "bytes=100-199"})
    assert part.status_code == 206 and part.content == whole.content[100:200]
    assert part.headers["content-range"] == f"bytes 100-199/{smooth['size']}"


def test_listing_filters_by_state_pair_and_product(idle_api: TestClient, catalog: Session):
    first, second, third = product_ids(catalog)
    ids = [
        idle_api.post("/api/jobs", json=_request(catalog, left=left, right=right)).json()["id"]
        for left, right in ((first, second), (first, third))
    ]
    idle_api.post(f"/api/jobs/{ids[0]}/cancel")
    page = idle_api.get("/api/jobs").json()
    assert page["total"] == 2 and [job["id"] for job in page["items"]] == ids[::-1]
    assert [j["id"] for j in idle_api.get("/api/jobs?state=queued").json()["items"]] == ids[1:]
    both = idle_api.get("/api/jobs?state=queued&state=cancelled").json()
    assert both["total"] == 2
    assert idle_api.get(f"/api/jobs?product={third}").json()["total"] == 1
    assert idle_api.get(f"/api/jobs?product={first}").json()["total"] == 2
    pair = catalog.scalars(
        select(Pair).where(Pair.left_id == first, Pair.right_id == second)
    ).first()
    if pair is not None:
        by_pair = idle_api.post("/api/jobs", json={"pair_id": pair.id, "left_window": WINDOW})
        assert by_pair.status_code == 201, by_pair.text
        assert (by_pair.json()["left_id"], by_pair.json()["right_id"]) == (first, second)
        assert idle_api.get(f"/api/jobs?pair_id={pair.id}").json()["total"] == 1
    assert idle_api.get("/api/jobs?state=lost").status_code == 422


def test_events_stream_progress_until_the_end(api: TestClient, catalog: Session):
    job_id = api.post(
        "/api/jobs", json=_request(catalog, parameters={"delay_s": 0.05, "band_rows": 32})
    ).json()["id"]
    events = []
    with api.stream("GET", f"/api/jobs/{job_id}/events") as stream:
        assert stream.headers["content-type"].startswith("text/event-stream")
        kind = None
        for line in stream.iter_lines():
            if line.startswith("event: "):
                kind = line.removeprefix("event: ")
            elif line.startswith("data: "):
                events.append((kind, json.loads(line.removeprefix("data: "))))
    assert events[-1] == ("end", {"state": "succeeded"})
    progress = [data["progress"] for kind, data in events if kind == "job"]
    assert progress == sorted(progress) and progress[-1] == 1.0 and len(progress) >= 4
    assert any(
        data["stage"] == "smooth" and 0 < data["stage_progress"]["smooth"] < 1
        for kind, data in events
        if kind == "job"
    )


def test_failing_stage_keeps_log_and_outputs_and_retry_resumes(
    api: TestClient, catalog: Session, job_settings: Settings, tmp_path: Path
):
    trigger = tmp_path / "broken"
    trigger.touch()
    job_id = api.post(
        "/api/jobs", json=_request(catalog, parameters={"fail_if_exists": str(trigger)})
    ).json()["id"]
    job = api_state(api, job_id, ("failed",))
    assert job["error_stage"] == "smooth"
    assert job["error_message"] == f"stage smooth failed: band 0: {trigger} exists (remove it)"
    assert [s["state"] for s in job["stages"]] == ["done", "failed", "pending"]
    job_dir = job_folder(job_settings.data_dir, job_id)
    assert (job_dir / "10-read/chip.npy").is_file() and (job_dir / "20-smooth.failed").is_dir()
    log = api.get(f"/api/jobs/{job_id}/log").text
    assert "stage smooth failed" in log and "job failed" in log

    trigger.unlink()
    assert api.post(f"/api/jobs/{job_id}/retry").json()["state"] in ("queued", "running")
    job = api_state(api, job_id, ("succeeded",))
    assert job["attempts"] == 2 and job["error_stage"] is None
    assert runs(job_dir) == ["read", "smooth", "smooth", "total"]
    assert "stage read: finished before with the same inputs, skipped" in (
        api.get(f"/api/jobs/{job_id}/log").text
    )
    assert api.post(f"/api/jobs/{job_id}/retry").status_code == 409


@pytest.mark.parametrize("stubborn", [False, True], ids=["between-tiles", "killed"])
def test_cancel_stops_a_running_job_within_5_s_and_frees_the_worker(
    api: TestClient, catalog: Session, stubborn: bool
):
    slow = {"delay_s": 0.5, "band_rows": 4, "stubborn": stubborn}
    job_id = api.post("/api/jobs", json=_request(catalog, parameters=slow)).json()["id"]
    wait_for(
        lambda: api.get(f"/api/jobs/{job_id}").json()["stage"] == "smooth", 30, "smooth to start"
    )
    started = time.monotonic()
    assert api.post(f"/api/jobs/{job_id}/cancel").json()["cancel_requested"] is True
    job = api_state(api, job_id, ("cancelled",), timeout=5)
    assert time.monotonic() - started < 5
    assert job["error_message"] == "cancelled at the user's request"
    quick = api.post("/api/jobs", json=_request(catalog)).json()["id"]
    api_state(api, quick, ("succeeded",), timeout=20)
    assert api.post(f"/api/jobs/{job_id}/cancel").status_code == 409


def test_cancel_a_queued_job_and_unknown_jobs(idle_api: TestClient, catalog: Session):
    job_id = idle_api.post("/api/jobs", json=_request(catalog)).json()["id"]
    assert idle_api.post(f"/api/jobs/{job_id}/cancel").json()["state"] == "cancelled"
    assert idle_api.get(f"/api/jobs/{job_id}/log").text == ""
    assert idle_api.get(f"/api/jobs/{job_id}/artifacts").json() == []
    for path in ("/api/jobs/0123456789abcdef0123456789abcdef", "/api/jobs/nope/log"):
        assert idle_api.get(path).status_code == 404


def test_artifacts_are_served_only_from_inside_the_job_folder(
    api: TestClient, catalog: Session, job_settings: Settings, tmp_path: Path
):
    job_id = api.post("/api/jobs", json=_request(catalog)).json()["id"]
    api_state(api, job_id, ("succeeded",))
    job_dir = job_folder(job_settings.data_dir, job_id)
    (tmp_path / "secret.txt").write_text("secret")
    (job_dir / "leak.txt").symlink_to(tmp_path / "secret.txt")
    base = f"/api/jobs/{job_id}/artifacts"
    for path in (
        "../../catalog.sqlite",
        "%2e%2e/%2e%2e/catalog.sqlite",
        "leak.txt",
        "20-smooth",
        "missing.tif",
    ):
        assert api.get(f"{base}/{path}").status_code == 404, path
    assert "leak.txt" not in {a["path"] for a in api.get(base).json()}


BAD_REQUESTS = [
    ({"left": "ch2_ohr_nrp_20000101T0000000000_d_img_d18"}, ["body", "left"], "no product"),
    ({"right": None}, ["body", "right"], "right is required"),
    ({"pair_id": 9999}, ["body", "pair_id"], "no pair 9999"),
    ({"left_window": [200, 0, 100, 100]}, ["body", "left_window"], "outside the image"),
    ({"right_window": [0, 300, 10, 40]}, ["body", "right_window"], "outside the image"),
    ({"left_window": [0, 0, 0, 10]}, ["body", "left_window"], "zero size"),
    ({"left_window": [0, 0, 10]}, ["body", "left_window"], "at least 4"),
    ({"parameters": {"speed": 3}}, ["body", "parameters", "speed"], "unknown job parameter"),
    ({"parameters": {"band_rows": "many"}}, ["body", "parameters", "band_rows"], "band_rows"),
    ({"parameters": {"left": "x"}}, ["body", "parameters", "left"], "field of the request"),
    ({"reference_dtm": 9999}, ["body", "reference_dtm"], "no reference DTM"),
    ({"reference_dtm": "/nowhere/nac.tif"}, ["body", "reference_dtm"], "no reference DTM"),
    ({"stages": "read..bake"}, ["body", "stages"], "unknown stage 'bake'"),
    ({"colour": "red"}, ["body", "colour"], "Extra inputs"),
    ({"stages": ""}, ["body", "stages"], "stages is empty"),
    ({"stages": "   "}, ["body", "stages"], "stages is empty"),
    ({"stages": 3}, ["body", "stages"], "valid string"),
    ({"left": 1}, ["body", "left"], "valid string"),
    ({"left": "x" * 256}, ["body", "left"], "at most 255"),
    ({"left": None, "right": None, "pair_id": "1"}, ["body", "pair_id"], "valid integer"),
    ({"left": None, "right": None, "pair_id": True}, ["body", "pair_id"], "valid integer"),
    ({"left": None, "right": None, "pair_id": 1.0}, ["body", "pair_id"], "valid integer"),
    ({"parameters": {f"p{n}": n for n in range(65)}}, ["body", "parameters"], "at most 64"),
]


@pytest.mark.parametrize(
    "change, loc, message",
    BAD_REQUESTS,
    ids=[".".join(loc[1:]) + f"-{i}" for i, (_, loc, _) in enumerate(BAD_REQUESTS)],
)
def test_bad_requests_are_rejected_naming_the_field(
    idle_api: TestClient, catalog: Session, change: dict, loc: list, message: str
):
    answer = idle_api.post("/api/jobs", json=_request(catalog, **change))
    assert answer.status_code == 422, answer.text
    [error] = answer.json()["detail"]
    assert error["loc"] == loc and message in error["msg"], error
    assert idle_api.get("/api/jobs").json()["total"] == 0


def test_a_catalogued_reference_dtm_and_a_stage_range_are_accepted(
    idle_api: TestClient, catalog: Session
):
    dtm = catalog.scalars(select(ReferenceDtm)).first()
    answer = idle_api.post(
        "/api/jobs", json=_request(catalog, reference_dtm=dtm.id, stages="read..smooth")
    )
    assert answer.status_code == 201, answer.text
    job = answer.json()
    assert job["spec"]["reference_dtm"] == dtm.path and job["selection"] == "read..smooth"
    assert [s["state"] for s in job["stages"]] == ["pending", "pending", "not selected"]


def test_a_pair_of_one_image_twice_is_refused(idle_api: TestClient, catalog: Session):
    left = product_ids(catalog)[0]
    answer = idle_api.post("/api/jobs", json=_request(catalog, right=left))
    assert answer.status_code == 422, answer.text
    [error] = answer.json()["detail"]
    assert error["loc"] == ["body", "right"] and "two different images" in error["msg"]
    assert idle_api.get("/api/jobs").json()["total"] == 0


@pytest.mark.parametrize("value", [1.0, True, "1"])
def test_a_reference_dtm_id_is_a_whole_number_or_a_path(
    idle_api: TestClient, catalog: Session, value
):
    answer = idle_api.post("/api/jobs", json=_request(catalog, reference_dtm=value))
    assert answer.status_code == 422, answer.text
    assert all(error["loc"][:2] == ["body", "reference_dtm"] for error in answer.json()["detail"])
    assert idle_api.get("/api/jobs").json()["total"] == 0


STEREO_PARAMETERS = [
    ("posting_m", -1),
    ("posting_m", "NaN"),
    ("posting_m", 1e-6),
    ("ncc_radius", -3),
    ("ground_height_m", "Infinity"),
    ("ncc_radius", 2.5),
    ("posting_m", "1"),
]


@pytest.mark.parametrize(
    "name, value", STEREO_PARAMETERS, ids=[f"{n}={v}" for n, v in STEREO_PARAMETERS]
)
def test_the_pipelines_parameters_are_checked_at_submission(
    job_settings: Settings, catalog: Session, name: str, value
):
    """The stereo pipeline's own parameters (pipeline.parameters), through the API: 422
    naming the parameter, nothing queued (NaN and Infinity written as JSON allows them
    to be read, by Python's parser)."""
    with TestClient(create_app(job_settings)) as api:  # the real pipeline
        number = value if not isinstance(value, str) or value == "1" else f"__{value}__"
        body = json.dumps(_request(catalog, parameters={name: number}))
        body = body.replace(f'"__{value}__"', str(value))
        answer = api.post("/api/jobs", content=body, headers={"Content-Type": "application/json"})
        assert answer.status_code == 422, answer.text
        [error] = answer.json()["detail"]
        assert error["loc"] == ["body", "parameters", name], error
        assert api.get("/api/jobs").json()["total"] == 0
