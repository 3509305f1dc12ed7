"""The review API's geolocation record, named downloads and landing-site hazards: the
align stage's shift as the job's done.json states it, files offered under
``<pair>_<window>_<layer>.tif`` and read back by rasterio, the hazard figures of a tilted
plane against its tilt, the overlay and the GeoTIFF exports on the DEM's grid, and the
refusals of bad hazard parameters."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
import rasterio
from fastapi.testclient import TestClient
from pyproj import CRS
from sqlalchemy.orm import Session

from pipeline.fileio import write_json
from review_support import dem_grid, make_job_dem
from server.core.models import Job
from server.core.settings import Settings

TILT_DEG = 10.0


def tilted(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A plane dipping TILT_DEG towards the east (m)."""
    return -1200.0 - np.tan(np.radians(TILT_DEG)) * x + 0.0 * y


@pytest.fixture
def job(client: TestClient, session: Session, settings: Settings, archive: Path):
    return make_job_dem(
        client, session, settings.data_dir, archive, surface=tilted, grid=dem_grid(posting=0.5)
    )


def align_done(job_dir: Path) -> dict:
    """A finished align stage that moved the DEM 1271 m east-north-east and 209 m down."""
    figures = {
        "aligned": True,
        "coarse_shift_m": [1200.0, 420.0],
        "coarse_confidence": 2.4,
        "vertical_shift_m": -209.0,
        "icp_fitness": 0.93,
        "icp_rmse_m": 1.1,
        "translation_m": [1200.5, 419.0, -209.2],
        "horizontal_shift_m": float(np.hypot(1200.5, 419.0)),
        "rotation_deg": 0.012,
        "residual_before": {"count": 900, "median": 208.0, "nmad": 6.0, "rmse": 240.0},
        "residual_after": {"count": 900, "median": 0.1, "nmad": 0.8, "rmse": 1.2},
    }
    (job_dir / "70-align").mkdir()
    write_json(
        {"stage": "align", "key": "k", "figures": figures}, job_dir / "70-align" / "done.json"
    )
    write_json(
        {"aligned": True, "matrix": np.eye(4).tolist()}, job_dir / "70-align" / "transform.json"
    )
    return figures


def test_the_detail_leads_with_the_align_stage_shift(client: TestClient, job, settings):
    assert client.get(f"/api/dems/{job.dem_id}").json()["geolocation"] is None
    figures = align_done(settings.data_dir / "jobs" / job.job_id)
    geolocation = client.get(f"/api/dems/{job.dem_id}").json()["geolocation"]
    assert geolocation["aligned"] is True
    assert geolocation["horizontal_m"] == pytest.approx(figures["horizontal_shift_m"])
    assert (geolocation["east_m"], geolocation["north_m"], geolocation["vertical_m"]) == (
        1200.5,
        419.0,
        -209.2,
    )
    assert geolocation["rotation_deg"] == 0.012 and geolocation["confidence"] == 2.4
    assert geolocation["residual_after"]["rmse"] == 1.2


def test_an_align_stage_that_kept_the_dem_says_why(client: TestClient, job, settings):
    folder = settings.data_dir / "jobs" / job.job_id / "70-align"
    folder.mkdir()
    write_json(
        {"figures": {"aligned": False, "skipped": "no reference_dtm in the job spec"}},
        folder / "done.json",
    )
    geolocation = client.get(f"/api/dems/{job.dem_id}").json()["geolocation"]
    assert geolocation["aligned"] is False and geolocation["horizontal_m"] is None
    assert "no reference_dtm" in geolocation["reason"]


def test_downloads_are_named_for_the_pair_and_window(client: TestClient, job, settings):
    detail = client.get(f"/api/dems/{job.dem_id}").json()
    offered = {d["layer"]: d for d in detail["downloads"]}
    assert list(offered) == ["dem"]  # no ortho, no validation in this job folder
    assert offered["dem"]["name"] == "ch2_left_ch2_right_0-0-100-100_dem.tif"
    answer = client.get(offered["dem"]["url"])
    assert answer.status_code == 200
    assert (
        'filename="ch2_left_ch2_right_0-0-100-100_dem.tif"' in answer.headers["content-disposition"]
    )
    with rasterio.open(io.BytesIO(answer.content)) as src:
        assert src.shape == job.grid.shape
        assert "Moon" in CRS.from_wkt(src.crs.to_wkt()).datum.name
    missing = client.get(f"/api/dems/{job.dem_id}/download/ortho")
    assert missing.status_code == 404 and "offers ['dem']" in missing.json()["detail"]


def test_an_earlier_stage_dem_names_its_stage(client: TestClient, job, settings):
    job_dir = settings.data_dir / "jobs" / job.job_id
    (job_dir / "80-fill").mkdir()
    (job_dir / "80-fill" / "dem.tif").write_bytes(job.dem.read_bytes())
    write_json({"figures": {}}, job_dir / "80-fill" / "done.json")
    names = [d["name"] for d in client.get(f"/api/dems/{job.dem_id}").json()["downloads"]]
    assert names == ["ch2_left_ch2_right_0-0-100-100_grid_dem.tif"]
    fill = client.get(f"/api/dems/job:{job.job_id}:fill").json()["downloads"]
    assert fill[0]["name"] == "ch2_left_ch2_right_0-0-100-100_dem.tif"


def test_hazards_of_a_tilted_plane(client: TestClient, job):
    answer = client.get(
        f"/api/dems/{job.dem_id}/hazards",
        params={"baseline_m": [2, 5], "max_slope_deg": 15, "ellipse": [-75, 50, 30, 20, 45]},
    )
    assert answer.status_code == 200, answer.text
    result = answer.json()
    assert [b["window_cells"] for b in result["baselines"]] == [5, 11]
    for baseline in result["baselines"]:
        assert baseline["slope_deg"]["median"] == pytest.approx(TILT_DEG, abs=0.5)
        assert baseline["roughness_m"]["max"] < 1e-3
    assert result["fractions"]["safe"] == 1.0
    assert result["ellipse"]["safe_fraction"] == 1.0
    assert result["ellipse"]["area_m2"] == pytest.approx(np.pi * 30 * 20, rel=0.02)
    steep = client.get(f"/api/dems/{job.dem_id}/hazards", params={"max_slope_deg": 5}).json()
    assert steep["fractions"]["steep"] == 1.0 and steep["fractions"]["safe"] == 0.0

    overlay = client.get(result["overlay_url"])
    assert overlay.status_code == 200 and overlay.headers["content-type"] == "image/png"
    exported = client.get(result["export_urls"]["slope_5m"])
    assert exported.status_code == 200
    with rasterio.open(io.BytesIO(exported.content)) as src:
        slope = src.read(1, masked=True)
        assert src.transform == job.grid.transform
        assert "Moon" in CRS.from_wkt(src.crs.to_wkt()).datum.name
    assert np.ma.median(slope) == pytest.approx(TILT_DEG, abs=0.01)
    codes = client.get(result["export_urls"]["hazard"])
    with rasterio.open(io.BytesIO(codes.content)) as src:
        assert src.dtypes[0] == "uint8" and src.nodata == 255


@pytest.mark.parametrize(
    "params, message",
    [
        ({"baseline_m": [500]}, "larger than the DEM"),
        ({"ellipse": [1e5, 1e5, 10, 10]}, "holds no cell"),
        ({"ellipse": [0, 0, -1, 10]}, "positive lengths"),
        ({"baseline_m": [1, 2, 3, 4, 5]}, "1 to 4 lander baselines"),
    ],
)
def test_bad_hazard_parameters_are_refused_with_the_reason(client, job, params, message):
    answer = client.get(f"/api/dems/{job.dem_id}/hazards", params=params)
    assert answer.status_code == 422 and message in answer.json()["detail"], answer.text


def _finish_stages_before_grid(job_dir: Path) -> None:
    for folder in ("10-crop", "20-match", "30-bundle", "40-stereo", "50-triangulate", "60-grid"):
        (job_dir / folder).mkdir(exist_ok=True)
        (job_dir / folder / "out.bin").write_bytes(folder.encode())
        done = {"stage": folder, "key": folder, "figures": {}, "seconds": 1.0}
        write_json(done, job_dir / folder / "done.json")


def test_a_dem_is_validated_later_by_a_job_on_its_own_stages(client, job, settings, session):
    source_dir = settings.data_dir / "jobs" / job.job_id
    refused = client.post(
        f"/api/dems/{job.dem_id}/validate", json={"reference_dtm": job.reference_id}
    )
    assert refused.status_code == 422 and "has not finished crop" in refused.json()["detail"]
    _finish_stages_before_grid(source_dir)
    row = session.get(Job, job.job_id)
    labels = {side: settings.data_dir / f"{side}.xml" for side in ("left", "right")}
    for path in labels.values():
        path.write_text("<label/>")
    row.spec = {**row.spec, **{side: str(path) for side, path in labels.items()}}
    session.commit()
    answer = client.post(
        f"/api/dems/{job.dem_id}/validate", json={"reference_dtm": job.reference_id}
    )
    assert answer.status_code == 201, answer.text
    queued = answer.json()
    assert queued["stages"] == "align..validate"
    detail = client.get(f"/api/jobs/{queued['job_id']}").json()
    assert detail["spec"]["reference_dtm"] == str(job.reference.resolve())
    assert detail["spec"]["left_window"] == [0, 0, 100, 100]
    new_dir = settings.data_dir / "jobs" / queued["job_id"]
    for name in ("10-crop/out.bin", "60-grid/dem.tif", "60-grid/done.json"):
        assert (new_dir / name).stat().st_ino == (source_dir / name).stat().st_ino  # linked
    assert not list((settings.data_dir / "jobs").glob(".seed-*"))
    not_a_dtm = client.post(f"/api/dems/{job.dem_id}/validate", json={"reference_dtm": job.dem_id})
    assert not_a_dtm.status_code == 422 and "not a catalogued reference DTM" in not_a_dtm.text
