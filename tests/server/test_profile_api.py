"""Profiles through the API: the raster's own values at the samples (a bilinear surface is
reproduced exactly by bilinear sampling), gaps at no-data, the reference and the figures,
lon/lat lines, CSV export, bad input, and saved profiles (GeoJSON in the job folder)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
from fastapi.testclient import TestClient
from pyproj import Transformer
from sqlalchemy.orm import Session

from pipeline.formats.raster import Grid
from pipeline.geometry.profile import lonlat_to_map
from review_support import dem_grid, make_job_dem, write_surface
from server.core.settings import Settings
from server.review.profiles import MAX_PROFILE_SAMPLES

VOID = (slice(100, 120), slice(140, 160))
"""Rows and columns of the DEM's no-data patch."""
LINE = [[-120.3, 60.2], [100.7, -70.9], [130.0, 40.0]]
"""A profile of three vertices (DEM map metres) that crosses the void."""


def bilinear(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """h = a + b x + c y + d x y (m), which bilinear interpolation reproduces exactly."""
    return -1200.0 + 0.2 * x - 0.15 * y + 0.002 * x * y


@pytest.fixture
def job(client: TestClient, session: Session, settings: Settings, archive: Path):
    voids = np.zeros((200, 300), bool)
    voids[VOID] = True
    return make_job_dem(
        client,
        session,
        settings.data_dir,
        archive,
        surface=bilinear,
        reference_surface=lambda x, y: bilinear(x, y) - 1.0,
        voids=voids,
    )


def sample(client: TestClient, dem_id: str, **body):
    return client.post(f"/api/dems/{dem_id}/profile", json=body)


def test_samples_are_the_rasters_bilinear_values_with_gaps(client: TestClient, job):
    answer = sample(client, job.dem_id, line=LINE)
    assert answer.status_code == 200, answer.text
    result = answer.json()
    samples = result["samples"]
    x = np.array([s["x"] for s in samples])
    y = np.array([s["y"] for s in samples])
    distance = np.array([s["distance_m"] for s in samples])
    assert result["spacing_m"] == 1.0 and result["reference"] == job.reference_id
    assert np.allclose(np.diff(distance)[:-1], 1.0)
    length = np.hypot(*np.diff(np.array(LINE), axis=0).T).sum()
    assert distance[-1] == pytest.approx(length) and result["figures"]["length_m"] == pytest.approx(
        length
    )
    col, row = (x + 150.0) - 0.5, (100.0 - y) - 0.5  # centre-based cell indices
    near_void = (
        (np.floor(row) + 1 >= VOID[0].start)
        & (np.floor(row) < VOID[0].stop)
        & (np.floor(col) + 1 >= VOID[1].start)
        & (np.floor(col) < VOID[1].stop)
    )
    dem = np.array([np.nan if s["dem_m"] is None else s["dem_m"] for s in samples])
    assert near_void.sum() > 10
    assert np.isnan(dem[near_void]).all() and np.isfinite(dem[~near_void]).all()
    assert np.abs(dem[~near_void] - bilinear(x, y)[~near_void]).max() < 1e-3
    reference = np.array(
        [np.nan if s["reference_m"] is None else s["reference_m"] for s in samples]
    )
    assert np.abs(reference - (bilinear(x, y) - 1.0)).max() < 1e-2  # no gaps in the NAC
    difference = [s["difference_m"] for s in samples]
    assert all((d is None) == v for d, v in zip(difference, near_void))
    figures = result["figures"]
    assert figures["count"] == int((~near_void).sum())
    assert figures["bias"] == pytest.approx(1.0, abs=1e-2)
    assert figures["rmse"] == pytest.approx(1.0, abs=1e-2) and figures["nmad"] < 1e-2


def test_samples_at_cell_centres_are_the_stored_values(client: TestClient, job):
    with rasterio.open(job.dem) as src:
        stored = src.read(1).astype(np.float64)
    line = [[-149.5 + 10, 99.5 - 20], [-149.5 + 10, 99.5 - 70]]  # down column 10
    samples = sample(client, job.dem_id, line=line)
    values = [s["dem_m"] for s in samples.json()["samples"]]
    assert values == stored[20:71, 10].tolist()


def test_lonlat_lines_and_a_coarser_spacing(client: TestClient, job):
    to_lonlat = Transformer.from_crs(
        job.grid.crs, "+proj=longlat +R=1737400 +no_defs", always_xy=True
    )
    lon, lat = to_lonlat.transform(*np.array(LINE).T)
    by_map = sample(client, job.dem_id, line=LINE, spacing_m=2.5).json()
    by_lonlat = sample(
        client, job.dem_id, lonlat=np.column_stack([lon % 360, lat]).tolist(), spacing_m=2.5
    ).json()
    assert by_map["spacing_m"] == 2.5 and len(by_map["samples"]) == len(by_lonlat["samples"])
    for a, b in zip(by_map["samples"], by_lonlat["samples"]):
        assert a["x"] == pytest.approx(b["x"], abs=1e-6)
        assert (a["dem_m"] is None) == (b["dem_m"] is None)


def test_csv_export_has_the_sampled_values(client: TestClient, job):
    as_json = sample(client, job.dem_id, line=LINE).json()["samples"]
    answer = client.post(
        f"/api/dems/{job.dem_id}/profile", params={"format": "csv"}, json={"line": LINE}
    )
    assert answer.status_code == 200 and answer.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(answer.text)))
    assert list(rows[0]) == [
        "distance_m",
        "x",
        "y",
        "lon",
        "lat",
        "dem_m",
        "reference_m",
        "difference_m",
    ]
    assert len(rows) == len(as_json)
    lon, lat = (np.array([float(row[key]) for row in rows]) for key in ("lon", "lat"))
    back = lonlat_to_map(lon, lat, Grid.of(job.dem).crs)  # the lon/lat are the map points'
    np.testing.assert_allclose(back[:, 0], [float(row["x"]) for row in rows], atol=1e-6)
    np.testing.assert_allclose(back[:, 1], [float(row["y"]) for row in rows], atol=1e-6)
    for row, expected in zip(rows, as_json):
        for key, value in expected.items():
            assert (row[key] == "") if value is None else float(row[key]) == value


@pytest.mark.parametrize(
    "body, words",
    [
        ({"line": [[0.0, 0.0]]}, "at least two vertices"),
        ({"line": [[5.0, 5.0], [5.0, 5.0]]}, "zero length"),
        ({"line": [[1000.0, 1000.0], [1200.0, 1100.0]]}, "does not cross"),
        ({"line": LINE, "lonlat": LINE}, "either line"),
        ({}, "either line"),
        ({"line": LINE, "spacing_m": 0.001}, f"limit of {MAX_PROFILE_SAMPLES} samples"),
        ({"line": LINE, "reference": "dtm:999"}, "no DEM 'dtm:999'"),
    ],
)
def test_bad_profiles_get_a_clear_422(client: TestClient, job, body: dict, words: str):
    answer = sample(client, job.dem_id, **body)
    assert answer.status_code in (404, 422), answer.text
    assert words in answer.json()["detail"]


def test_bad_vertices_and_spacing_are_refused_by_the_schema(client: TestClient, job):
    for body in ({"line": [[0.0, 0.0, 1.0], [1.0, 1.0, 1.0]]}, {"line": LINE, "spacing_m": -1}):
        assert sample(client, job.dem_id, **body).status_code == 422


def test_a_reference_of_another_body_is_refused(client: TestClient, job, settings: Settings):
    utm = dem_grid(shape=(50, 50), origin=(500_000.0, 4_000_000.0), crs="EPSG:32633")
    write_surface(settings.data_dir / "mosaics" / "earth.tif", bilinear, utm)
    answer = sample(client, job.dem_id, line=LINE, reference="mosaic:earth")
    assert answer.status_code == 422 and "another body" in answer.json()["detail"]


def test_saved_profiles_round_trip_through_geojson(client: TestClient, job, settings: Settings):
    base = f"/api/dems/{job.dem_id}/profiles"
    assert client.get(base).json() == []
    created = client.post(base, json={"name": "crater rim", "line": LINE})
    assert created.status_code == 201, created.text
    profile = created.json()
    assert profile["name"] == "crater rim" and profile["dem"] == job.dem_id
    assert np.allclose(profile["line"], LINE, atol=1e-6)
    stored = json.loads((settings.data_dir / "jobs" / job.job_id / "profiles.geojson").read_text())
    assert stored["type"] == "FeatureCollection"
    feature = stored["features"][0]
    assert feature["geometry"]["type"] == "LineString" and feature["id"] == profile["id"]
    lon, lat = np.array(feature["geometry"]["coordinates"]).T
    assert ((24.9 < lon) & (lon < 25.1) & (-13.1 < lat) & (lat < -12.9)).all()
    second = client.post(
        base, json={"name": "mare", "lonlat": feature["geometry"]["coordinates"][:2]}
    ).json()
    assert [p["name"] for p in client.get(base).json()] == ["crater rim", "mare"]
    assert client.delete(f"{base}/{profile['id']}").status_code == 204
    assert [p["id"] for p in client.get(base).json()] == [second["id"]]
    again = client.delete(f"{base}/{profile['id']}")
    assert again.status_code == 404 and "no saved profile" in again.json()["detail"]


def test_saving_a_line_off_the_dem_is_refused(client: TestClient, job):
    answer = client.post(
        f"/api/dems/{job.dem_id}/profiles",
        json={"name": "away", "line": [[900.0, 900.0], [950.0, 950.0]]},
    )
    assert answer.status_code == 422 and "does not cross" in answer.json()["detail"]
    assert (
        client.post(f"/api/dems/{job.dem_id}/profiles", json={"name": "", "line": LINE}).status_code
        == 422
    )


def test_mosaic_profiles_are_kept_beside_the_mosaic(client: TestClient, settings: Settings):
    write_surface(settings.data_dir / "mosaics" / "m1.tif", bilinear, dem_grid())
    answer = client.post("/api/dems/mosaic:m1/profiles", json={"name": "a", "line": LINE})
    assert answer.status_code == 201
    assert (settings.data_dir / "mosaics" / "m1.profiles.geojson").is_file()
    without_reference = sample(client, "mosaic:m1", line=LINE).json()
    assert without_reference["reference"] is None
    assert all(s["reference_m"] is None for s in without_reference["samples"])
    assert without_reference["figures"]["count"] == 0
