"""Mosaic jobs through the API and the embedded worker: two real DEMs in two map
projections over a catalogued NAC DTM, blended by the job queue into the same GeoTIFF as
pipeline.stages.mosaic run directly, each DEM in its place, listed and rendered by the review;
the requests refused before anything is queued (each naming its field), a DEM of another
body among them."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
import rasterio
from affine import Affine
from fastapi.testclient import TestClient
from pyproj import Transformer

from jobs_support import QUICK_ENV, api_state
from pipeline.formats.raster import Grid, hillshade, read_dem
from pipeline.stages.mosaic import mosaic
from review_support import DEM_CRS, dem_grid, ingest, waves, write_reference, write_surface
from server.api.app import create_app
from server.core.settings import Settings

B_BIAS_M = 3.0
"""Heights of DEM b are the test surface plus this (m): the mosaic shows which DEM it took."""
MARS_EQC = "+proj=eqc +R=3396190 +units=m +no_defs"


def raised(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The test surface B_BIAS_M higher (x, y in the DEM map's metres)."""
    return waves(x, y) + B_BIAS_M


@pytest.fixture
def mosaic_settings(tmp_path: Path, database_url: str, archive: Path) -> Settings:
    """Settings on the database with quick heartbeats and no Dask, reading ``archive``."""
    data_dir = tmp_path / "data"
    data_dir.mkdir()
    env = {**QUICK_ENV, "DATABASE_URL": database_url, "OHRC_ARCHIVE_ROOTS": str(archive)}
    return Settings.from_env(env, data_dir=data_dir)


def _client(settings: Settings, worker: bool) -> Iterator[TestClient]:
    with TestClient(create_app(settings, worker=worker)) as client:
        yield client


@pytest.fixture
def api(mosaic_settings: Settings) -> Iterator[TestClient]:
    """The application with its embedded worker running the default pipelines."""
    yield from _client(mosaic_settings, worker=True)


@pytest.fixture
def idle_api(mosaic_settings: Settings) -> Iterator[TestClient]:
    """The application without a worker: nothing submitted runs."""
    yield from _client(mosaic_settings, worker=False)


@pytest.fixture
def dems(mosaic_settings: Settings, archive: Path) -> dict[str, Path]:
    """DEM a (300 x 200 m, local stereographic, 1 m) and DEM b (300 x 200 m shifted 100 m
    east and 50 m south, equirectangular, 1 m, B_BIAS_M higher) as mosaics of the data
    directory, and the NAC beneath them (500 x 400 m, equirectangular, 2 m) in the archive."""
    mosaics = mosaic_settings.data_dir / "mosaics"
    return {
        "a": write_surface(mosaics / "a.tif", waves, dem_grid()),
        "b": write_reference(
            mosaics / "b.tif", raised, dem_grid(origin=(-50.0, 50.0)), margin_m=0.0
        ),
        "nac": write_reference(
            archive / "nac.tif",
            waves,
            dem_grid(shape=(400, 500), origin=(-250.0, 200.0)),
            posting=2.0,
        ),
    }


def _refusal(answer) -> tuple[tuple, str]:
    """The field (its location without "body") and message of a 422 answer."""
    assert answer.status_code == 422, answer.text
    [error] = answer.json()["detail"]
    return tuple(error["loc"][1:]), error["msg"]


def _png(answer) -> np.ndarray:
    """RGBA pixels of a PNG tile."""
    assert answer.status_code == 200, answer.text
    bgra = cv2.imdecode(np.frombuffer(answer.content, np.uint8), cv2.IMREAD_UNCHANGED)
    return bgra[..., [2, 1, 0, 3]].astype(np.int64)


def _in_dem_map(grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """The mosaic grid's cell centres in DEM a's map (m)."""
    x, y = grid.centres()
    return Transformer.from_crs(grid.crs, DEM_CRS, always_xy=True).transform(x, y)


def test_a_mosaic_job_blends_two_dems_in_two_projections_over_the_nac(
    api: TestClient, dems: dict[str, Path], tmp_path: Path
):
    nac_id = ingest(api, dems["nac"])
    answer = api.post(
        "/api/mosaics",
        json={"name": "rim", "dems": ["mosaic:b", "mosaic:a"], "reference_dtm": nac_id},
    )
    assert answer.status_code == 201, answer.text
    queued = answer.json()
    assert (queued["kind"], queued["name"], queued["left_id"], queued["right_id"]) == (
        "mosaic",
        "rim",
        None,
        None,
    )
    assert [stage["name"] for stage in queued["stages"]] == ["mosaic"]
    assert queued["spec"]["blend_px"] == 14 and queued["spec"]["dem_ids"] == [
        "mosaic:b",
        "mosaic:a",
    ]
    job = api_state(api, queued["id"], ("succeeded", "failed"), timeout=120)
    assert job["state"] == "succeeded", job["error_message"]
    [stage] = job["stages"]
    assert (stage["state"], stage["figures"]["blend_px"]) == ("done", 14)
    assert [Path(entry["path"]).name for entry in stage["figures"]["inputs"]] == [
        "b.tif",
        "a.tif",
        "nac.tif",
    ]

    dem_id = f"job:{job['id']}:mosaic"
    result = api.app.state.settings.data_dir / "jobs" / job["id"] / "90-mosaic" / "dem.tif"
    direct = tmp_path / "direct" / "dem.tif"
    direct.parent.mkdir()
    mosaic([(dems["b"], 2.0), (dems["a"], 1.0)], direct, 14, nac=dems["nac"])
    assert result.read_bytes() == direct.read_bytes()

    heights, grid = read_dem(result)  # on b's grid, a reprojected onto it, each in place:
    assert grid.same_crs(Grid.of(dems["b"])) and grid.posting_m == Grid.of(dems["b"]).posting_m
    x, y = _in_dem_map(grid)
    regions = {
        "a alone": ((x > -130) & (x < -70) & (y > -80) & (y < 80), waves),
        "b on top": ((x > 10) & (x < 210) & (y > -130) & (y < 30), raised),
        "the NAC alone": ((x > 160) & (x < 245) & (y > 55) & (y < 95), waves),
    }
    for name, (cells, surface) in regions.items():  # 20 m and more from other edges
        assert cells.sum() > 1000, name
        assert np.abs(heights[cells] - surface(x, y)[cells]).max() < 0.05, name

    listed = {item["id"]: item for item in api.get("/api/dems").json()}
    assert listed[dem_id]["label"] == f"mosaic rim (mosaic, job {job['id'][:8]})"
    assert (listed[dem_id]["kind"], listed[dem_id]["reference"]) == ("job", nac_id)
    detail = api.get(f"/api/dems/{dem_id}").json()
    assert detail["crs_proj"].startswith("+proj=eqc") and detail["reference"] == nac_id
    matrix = api.get(f"/api/dems/{dem_id}/tiles").json()
    tile = _png(api.get(f"/api/dems/{dem_id}/tiles/{matrix['max_zoom']}/0/0.png"))
    rows, cols = min(grid.shape[0], 256), min(grid.shape[1], 256)
    shade = hillshade(heights, grid.posting_m)[1 : rows - 1, 1 : cols - 1]
    drawn = tile[1 : rows - 1, 1 : cols - 1]
    valid = np.isfinite(shade) & (drawn[..., 3] == 255)
    assert valid.mean() > 0.5
    assert np.abs(drawn[..., 0][valid] / 255.0 - shade[valid]).max() <= 1 / 255 + 1e-9

    artifacts = {a["path"] for a in api.get(f"/api/jobs/{job['id']}/artifacts").json()}
    assert {
        "job.json",
        "log.txt",
        "90-mosaic/dem.tif",
        "90-mosaic/dem_source.tif",
        "90-mosaic/dem_weight.tif",
        "90-mosaic/done.json",
    } <= artifacts
    assert "job succeeded" in api.get(f"/api/jobs/{job['id']}/log").text
    [listed_job] = api.get("/api/jobs").json()["items"]
    assert (listed_job["kind"], listed_job["name"]) == ("mosaic", "rim")


def _write_mars_dem(path: Path) -> Path:
    """A small DEM GeoTIFF in a Martian equirectangular CRS."""
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=32,
        height=32,
        count=1,
        dtype="float32",
        crs=MARS_EQC,
        transform=Affine(5, 0, 0, 0, -5, 0),
        nodata=-32768.0,
    ) as dst:
        dst.write(np.zeros((32, 32), np.float32), 1)
    return path


@pytest.mark.parametrize(
    "changes, field, words",
    [
        ({"dems": ["mosaic:nothing"]}, ("dems", 0), "GET /api/dems"),
        ({"dems": []}, ("dems",), "at least 1"),
        ({"dems": ["mosaic:a", "mosaic:b", "mosaic:a"]}, ("dems", 2), "give each DEM once"),
        ({"name": "../rim"}, ("name",), "file stem"),
        ({"name": "two words"}, ("name",), "file stem"),
        ({"blend_px": 0}, ("blend_px",), "greater than 0"),
        ({"blend_px": -3}, ("blend_px",), "greater than 0"),
        ({"posting_m": 0}, ("posting_m",), "greater than 0"),
        ({"posting_m": 0.0001}, ("posting_m",), "cells a mosaic may have"),
        ({"reference_dtm": "mosaic:b"}, ("reference_dtm",), "not a reference DTM"),
        ({"reference_dtm": "dtm:999"}, ("reference_dtm",), "GET /api/dems"),
        ({"dems": ["mosaic:a", "mosaic:mars"]}, ("dems", 1), "another body"),
    ],
)
def test_bad_requests_are_refused_naming_the_field_and_queue_nothing(
    idle_api: TestClient, dems: dict[str, Path], changes: dict, field: tuple, words: str
):
    _write_mars_dem(dems["a"].parent / "mars.tif")
    body = {"name": "rim", "dems": ["mosaic:a", "mosaic:b"], **changes}
    where, message = _refusal(idle_api.post("/api/mosaics", json=body))
    assert where == field and words in message, message
    assert idle_api.get("/api/jobs").json()["total"] == 0


def test_the_nac_cannot_also_be_a_dem(idle_api: TestClient, dems: dict[str, Path]):
    nac_id = ingest(idle_api, dems["nac"])
    where, message = _refusal(
        idle_api.post(
            "/api/mosaics",
            json={"name": "rim", "dems": ["mosaic:a", nac_id], "reference_dtm": nac_id},
        )
    )
    assert where == ("reference_dtm",) and "also among dems" in message
