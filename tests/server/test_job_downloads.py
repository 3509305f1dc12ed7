"""A job's files download under names that say what they are (``<pair>_<window>_dem.tif``
for the final DEM), and its report is refused until the validate stage has run."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from server.jobs import queue
from server.jobs.files import job_folder


def _job_with_files(session: Session, data_dir: Path, spec: dict, pair_id: int | None) -> str:
    """A queued job whose folder holds the grid and fill stages' DEMs and an ortho image."""
    job = queue.submit(session, spec, "left", "right", pair_id=pair_id)
    folder = job_folder(data_dir, job.id)
    for path in ("60-grid/dem.tif", "60-grid/ortho.tif", "80-fill/dem.tif", "job.json"):
        (folder / path).parent.mkdir(parents=True, exist_ok=True)
        (folder / path).write_bytes(b"II*\x00" + path.encode())
    return job.id


def _name(client: TestClient, job_id: str, path: str) -> str:
    answer = client.get(f"/api/jobs/{job_id}/artifacts/{path}")
    assert answer.status_code == 200, answer.text
    disposition = answer.headers["content-disposition"]
    assert disposition.startswith("attachment;")
    return disposition.split('filename="')[1].rstrip('"')


def test_downloads_are_named_for_the_pair_and_window(
    client: TestClient, session: Session, settings
):
    spec = {"left_window": [0, 32, 256, 256], "pair_id": 12}
    job_id = _job_with_files(session, settings.data_dir, spec, 12)
    assert _name(client, job_id, "80-fill/dem.tif") == "pair12_0-32-256x256_dem.tif"  # final
    assert _name(client, job_id, "60-grid/dem.tif") == "pair12_0-32-256x256_60-grid_dem.tif"
    assert _name(client, job_id, "60-grid/ortho.tif") == "pair12_0-32-256x256_60-grid_ortho.tif"
    assert _name(client, job_id, "job.json") == "pair12_0-32-256x256_job.json"
    mosaic = _job_with_files(session, settings.data_dir, {"name": "rim west"}, None)
    assert _name(client, mosaic, "80-fill/dem.tif") == "mosaic-rim-west_dem.tif"


def test_the_report_needs_the_validate_stage(client: TestClient, session: Session, settings):
    job_id = _job_with_files(session, settings.data_dir, {"left_window": [0, 0, 8, 8]}, 1)
    answer = client.get(f"/api/jobs/{job_id}/report")
    assert answer.status_code == 409
    assert "validate" in answer.json()["detail"]
    assert client.get("/api/jobs/" + "0" * 32 + "/report").status_code == 404
