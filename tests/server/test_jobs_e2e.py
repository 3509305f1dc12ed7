"""End to end: the stereo pipeline as a job over the tiny synthetic pair, through the API
and the embedded worker, cancelled during the bundle adjustment and retried; the resumed
job skips its finished stages and its DEM is bit-identical to that of an uninterrupted job."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from jobs_support import WINDOW, api_state, product_ids, wait_for
from pipeline.pipelines.stereo import STAGES
from server.api.app import create_app
from server.core.settings import Settings
from server.jobs.files import job_folder


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_stereo_job_cancelled_retried_and_bit_identical(job_settings: Settings, catalog: Session):
    left, right = product_ids(catalog)[:2]
    request = {"left": left, "right": right, "left_window": WINDOW}
    with TestClient(create_app(job_settings, worker=True)) as api:
        answer = api.post("/api/jobs", json=request)
        assert answer.status_code == 201, answer.text
        job_id = answer.json()["id"]
        wait_for(
            lambda: api.get(f"/api/jobs/{job_id}").json()["stage"] == "bundle",
            120,
            "the bundle adjustment to start",
        )
        api.post(f"/api/jobs/{job_id}/cancel")
        cancelled = api_state(api, job_id, ("cancelled",), 5)
        assert [s["state"] for s in cancelled["stages"]][:3] == ["done", "done", "pending"]

        api.post(f"/api/jobs/{job_id}/retry")
        job = api_state(api, job_id, ("succeeded", "failed"), 300)
        assert job["state"] == "succeeded", job["error_message"]
        log = api.get(f"/api/jobs/{job_id}/log").text
        dem = api.get(f"/api/jobs/{job_id}/artifacts/60-grid/dem.tif")
        head = api.get(
            f"/api/jobs/{job_id}/artifacts/60-grid/dem.tif", headers={"Range": "bytes=0-3"}
        )
        tiled = api.get(f"/api/jobs/{job_id}/tiles").json()
        uninterrupted = api.post("/api/jobs", json=request).json()["id"]
        assert api_state(api, uninterrupted, ("succeeded", "failed"), 300)["state"] == ("succeeded")
    assert [s["name"] for s in job["stages"]] == [stage.name for stage in STAGES]
    assert {s["state"] for s in job["stages"]} == {"done"}
    assert job["stages"][-1]["figures"]["posting_m"] > 0
    for name in ("crop", "match"):
        assert f"stage {name}: finished before with the same inputs, skipped" in log
    assert [(s["stage"], s["state"]) for s in tiled] == [
        ("stereo", "done"),
        ("triangulate", "done"),
        ("grid", "done"),
    ]
    assert tiled[0]["tiles"] == [{"id": "r0c0", "window": [0, 0, *WINDOW[2:]], "state": "done"}]
    assert head.status_code == 206 and head.content == dem.content[:4]
    reference = job_folder(job_settings.data_dir, uninterrupted) / "60-grid/dem.tif"
    assert dem.content == reference.read_bytes()
