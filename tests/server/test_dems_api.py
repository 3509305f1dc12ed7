"""DEM review API: listing, metadata, 404s, the tile matrix, and tile pixels against
independent computations (pipeline.formats.raster.hillshade of the same window, closed forms on a
plane, the difference colours of a known difference field, two layers in two CRSs)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from pipeline.fileio import write_json
from pipeline.formats.raster import hillshade, read_dem
from review_support import REFERENCE_CRS, dem_grid, make_job_dem, waves, write_surface
from server.core.settings import Settings
from server.review.styles import DIFFERENCE, SLOPE, SLOPE_MAX_DEG
from server.review.tiles import TileMatrix
from server.review.warp import source_points, transformer

GRADIENT = np.array([0.3, -0.4])
"""dz/dx (east) and dz/dy (north) of the test plane."""


def png(response) -> np.ndarray:
    """RGBA pixels of a PNG response."""
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "image/png"
    bgra = cv2.imdecode(np.frombuffer(response.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert bgra.shape == (256, 256, 4)
    return bgra[..., [2, 1, 0, 3]].astype(np.int64)


def plane(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return -800.0 + GRADIENT[0] * x + GRADIENT[1] * y


@pytest.fixture
def job(client: TestClient, session: Session, settings: Settings, archive: Path):
    return make_job_dem(client, session, settings.data_dir, archive)


@pytest.fixture
def plane_mosaic(settings: Settings) -> str:
    """A mosaic of a tilted plane (600 x 400 cells: two zoom levels below native)."""
    write_surface(
        settings.data_dir / "mosaics" / "plane.tif",
        plane,
        dem_grid(shape=(400, 600), origin=(-300.0, 200.0)),
    )
    return "mosaic:plane"


def test_listing_names_every_dem_without_paths(
    client: TestClient, job, plane_mosaic: str, tmp_path: Path
):
    listing = client.get("/api/dems")
    assert listing.status_code == 200
    items = {item["id"]: item for item in listing.json()}
    assert set(items) == {job.dem_id, plane_mosaic, job.reference_id}
    assert str(tmp_path) not in listing.text
    assert items[job.dem_id] | {"modified": None} == {
        "id": job.dem_id,
        "kind": "job",
        "label": f"ch2_left / ch2_right (grid, job {job.job_id[:8]})",
        "job_id": job.job_id,
        "stage": "grid",
        "width": 300,
        "height": 200,
        "posting_m": 1.0,
        "reference": job.reference_id,
        "modified": None,
    }
    assert items[plane_mosaic]["kind"] == "mosaic" and items[plane_mosaic]["reference"] is None
    assert items[job.reference_id]["kind"] == "dtm"


def test_metadata_of_a_job_dem(client: TestClient, job, settings: Settings):
    detail = client.get(f"/api/dems/{job.dem_id}").json()
    heights, _ = read_dem(job.dem)
    assert detail["crs_proj"].startswith("+proj=stere") and "+R=1737400" in detail["crs_proj"]
    assert "PROJCRS" in detail["crs_wkt"] or "PROJCS" in detail["crs_wkt"]
    assert detail["bounds"] == {"left": -150.0, "bottom": -100.0, "right": 150.0, "top": 100.0}
    assert detail["lonlat"]["lon_min"] < 25.0 < detail["lonlat"]["lon_max"]
    assert detail["lonlat"]["lat_min"] < -13.0 < detail["lonlat"]["lat_max"]
    assert detail["height_min_m"] == pytest.approx(np.nanmin(heights))
    assert detail["height_max_m"] == pytest.approx(np.nanmax(heights))
    assert (detail["nodata_fraction"], detail["reference"], detail["reference_label"]) == (
        0.0,
        job.reference_id,
        "nac.tif",
    )
    assert detail["validation"] is None and detail["has_ortho"] is False
    figures = {"rmse_m": 0.41, "nmad_m": 0.2}
    (settings.data_dir / "jobs" / job.job_id / "95-validate").mkdir()
    write_json(figures, settings.data_dir / "jobs" / job.job_id / "95-validate" / "figures.json")
    assert client.get(f"/api/dems/{job.dem_id}").json()["validation"] == figures


@pytest.mark.parametrize(
    "dem_id",
    [
        "job:0123456789abcdef0123456789abcdef:grid",
        "dtm:999",
        "mosaic:..%2F..%2Fcatalog",
        "mosaic:.hidden",
        "dem.tif",
        "job:../../x:grid",
    ],
)
def test_unknown_ids_are_404(client: TestClient, dem_id: str):
    for path in ("", "/tiles", "/tiles/0/0/0.png", "/legend", "/profiles"):
        answer = client.get(f"/api/dems/{dem_id}{path}")
        assert answer.status_code == 404, (dem_id, path)
        if "%2F" not in dem_id and path != "/tiles/0/0/0.png" or dem_id == "dtm:999":
            assert "GET /api/dems" in answer.json()["detail"]


def test_a_job_dem_linked_outside_the_job_folders_is_not_served(
    client: TestClient, job, tmp_path: Path
):
    outside = tmp_path / "elsewhere.tif"
    job.dem.rename(outside)
    job.dem.symlink_to(outside)
    assert job.dem_id not in {item["id"] for item in client.get("/api/dems").json()}
    for path in ("", "/tiles/0/0/0.png"):
        assert client.get(f"/api/dems/{job.dem_id}{path}").status_code == 404


def test_unknown_stage_of_a_known_job_is_404(client: TestClient, job):
    assert client.get(f"/api/dems/job:{job.job_id}:align").status_code == 404


def test_tile_matrix(client: TestClient, job):
    matrix = client.get(f"/api/dems/{job.dem_id}/tiles").json()
    assert matrix["crs"].startswith("+proj=stere")
    assert (matrix["extent"], matrix["origin"]) == ([-150.0, -100.0, 150.0, 100.0], [-150.0, 100.0])
    assert (matrix["tile_size"], matrix["max_zoom"], matrix["resolutions"]) == (256, 1, [2.0, 1.0])
    assert matrix["url"] == f"/api/dems/{job.dem_id}/tiles/{{z}}/{{x}}/{{y}}.png"
    for z, x, y in ((2, 0, 0), (1, 2, 0), (1, 0, 1), (0, 1, 0), (-1, 0, 0)):
        answer = client.get(f"/api/dems/{job.dem_id}/tiles/{z}/{x}/{y}.png")
        assert answer.status_code == 404 and "outside" in answer.json()["detail"]


@pytest.mark.parametrize("azimuth, elevation", [(315.0, 45.0), (120.0, 20.0)])
def test_hillshade_tiles_equal_the_hillshade_of_the_dem(
    client: TestClient, job, azimuth, elevation
):
    heights, grid = read_dem(job.dem)
    expected = hillshade(heights, grid.posting_m, azimuth, elevation)
    tiles = [
        png(
            client.get(
                f"/api/dems/{job.dem_id}/tiles/1/{x}/0.png",
                params={"azimuth": azimuth, "elevation": elevation},
            )
        )
        for x in (0, 1)
    ]
    mosaic = np.concatenate(tiles, axis=1)[:200, :300]
    inner = (slice(1, -1), slice(1, -1))  # the DEM's edge cells need cells beyond it
    assert (mosaic[inner][..., 3] == 255).all()
    assert np.abs(mosaic[inner][..., 0] / 255.0 - expected[inner]).max() <= 1 / 255 + 1e-9
    assert (np.concatenate(tiles, axis=1)[200:, :, 3] == 0).all()  # beyond the DEM
    assert (tiles[1][:, 44:, 3] == 0).all()


def test_plane_tiles_match_closed_forms_at_every_zoom(client: TestClient, plane_mosaic: str):
    slope = np.degrees(np.arctan(np.hypot(*GRADIENT)))
    azimuth, elevation = np.radians(315.0), np.radians(45.0)
    sun = np.array(
        [
            np.sin(azimuth) * np.cos(elevation),
            np.cos(azimuth) * np.cos(elevation),
            np.sin(elevation),
        ]
    )
    shade = (-GRADIENT @ sun[:2] + sun[2]) / np.sqrt(1 + GRADIENT @ GRADIENT)
    aspect = np.arctan2(-GRADIENT[0], -GRADIENT[1])
    suns = np.radians([225.0, 270.0, 315.0, 360.0])
    lit = [
        (
            -GRADIENT @ [np.sin(a) * np.cos(elevation), np.cos(a) * np.cos(elevation)]
            + np.sin(elevation)
        )
        / np.sqrt(1 + GRADIENT @ GRADIENT)
        for a in suns
    ]
    multi = sum(np.cos(aspect - a) ** 2 * v for a, v in zip(suns, lit)) / 2
    slope_colour = SLOPE.colours(np.array([slope]), 0.0, SLOPE_MAX_DEG)[0]
    for z in (0, 1, 2):
        for style, expected in (
            ("hillshade", np.full(3, shade * 255)),
            ("multidirectional", np.full(3, multi * 255)),
            ("slope", slope_colour),
        ):
            tile = png(
                client.get(f"/api/dems/{plane_mosaic}/tiles/{z}/0/0.png", params={"style": style})
            )
            rows, cols = 400 // 2 ** (2 - z), min(600 // 2 ** (2 - z), 256)
            assert (tile[1 : rows - 1, 1 : cols - 1, 3] == 255).all()
            assert (tile[rows:, :, 3] == 0).all() and (tile[:, cols + 1 :, 3] == 0).all()
            # 3 pixels off the DEM's edges: the COG's overviews are cubic, not exact there
            inner = tile[3 : rows - 3, 3 : cols - 3]
            assert np.abs(inner[..., :3] - expected).max() <= 1.0, (z, style)


def test_legends(client: TestClient, job, plane_mosaic: str):
    relief = client.get(f"/api/dems/{job.dem_id}/legend", params={"style": "color-relief"})
    detail = client.get(f"/api/dems/{job.dem_id}").json()
    assert relief.json()["units"] == "m"
    assert (relief.json()["min"], relief.json()["max"]) == (
        detail["height_min_m"],
        detail["height_max_m"],
    )
    slope = client.get(f"/api/dems/{plane_mosaic}/legend", params={"style": "slope"}).json()
    assert (slope["units"], slope["min"], slope["max"]) == ("deg", 0.0, SLOPE_MAX_DEG)
    assert slope["stops"][0] == {"value": 0.0, "color": "#ffffff"}
    missing = client.get(f"/api/dems/{plane_mosaic}/legend", params={"style": "difference"})
    assert missing.status_code == 422 and "reference" in missing.json()["detail"]


def test_difference_tiles_show_a_known_difference(
    client: TestClient, session: Session, settings: Settings, archive: Path
):
    tilt = 0.02  # DEM - reference = tilt * x, from -3 m (west) to +3 m (east)
    job = make_job_dem(
        client,
        session,
        settings.data_dir,
        archive,
        reference_surface=lambda x, y: waves(x, y) - tilt * x,
    )
    x, _ = job.grid.centres()
    limit = np.percentile(np.abs(tilt * x), 98)
    legend = client.get(f"/api/dems/{job.dem_id}/legend", params={"style": "difference"}).json()
    assert legend["min"] == pytest.approx(-limit, abs=2e-3)
    assert legend["max"] == pytest.approx(limit, abs=2e-3)
    assert [s["color"] for s in legend["stops"]][2] == "#f7f7f7" and legend["units"] == "m"
    tiles = [
        png(client.get(f"/api/dems/{job.dem_id}/tiles/1/{i}/0.png", params={"style": "difference"}))
        for i in (0, 1)
    ]
    mosaic = np.concatenate(tiles, axis=1)[:200, :300]
    expected = DIFFERENCE.colours(tilt * x, -limit, limit)
    assert (mosaic[..., 3] == 255).all()
    assert np.abs(mosaic[..., :3] - expected).max() <= 2
    assert tuple(mosaic[100, 150, :3]) == pytest.approx((247, 247, 247), abs=2)  # d = 0


def test_reference_layer_is_drawn_on_the_dem_tiles(client: TestClient, job):
    for x in (0, 1):
        url = f"/api/dems/{job.dem_id}/tiles/1/{x}/0.png"
        dem = png(client.get(url))
        reference = png(client.get(url, params={"layer": "reference"}))
        both = (dem[..., 3] == 255) & (reference[..., 3] == 255)
        assert both.sum() >= 0.98 * (dem[..., 3] == 255).sum()
        assert np.abs(dem[both][:, 0] - reference[both][:, 0]).max() <= 3
    relief = png(
        client.get(
            f"/api/dems/{job.dem_id}/tiles/1/0/0.png",
            params={"style": "color-relief", "layer": "reference"},
        )
    )
    assert (relief[5:195, 5:250, 3] == 255).all()


def test_reference_layer_needs_a_reference(client: TestClient, plane_mosaic: str, job):
    url = f"/api/dems/{plane_mosaic}/tiles/0/0/0.png"
    answer = client.get(url, params={"layer": "reference"})
    assert answer.status_code == 422 and "reference=dtm:<id>" in answer.json()["detail"]
    chosen = client.get(url, params={"layer": "reference", "reference": job.reference_id})
    assert chosen.status_code == 200
    assert client.get(url, params={"style": "bogus"}).status_code == 422


def test_tiles_carry_an_etag(client: TestClient, job):
    url = f"/api/dems/{job.dem_id}/tiles/0/0/0.png"
    first = client.get(url)
    again = client.get(url, headers={"If-None-Match": first.headers["etag"]})
    assert again.status_code == 304
    other = client.get(
        url, params={"azimuth": 10}, headers={"If-None-Match": first.headers["etag"]}
    )
    assert other.status_code == 200


def test_tile_centres_in_another_crs_match_the_direct_projection():
    grid = TileMatrix(dem_grid(shape=(4096, 4096), origin=(-2048.0, 2048.0))).tile_grid(0, 0, 0, 1)
    x, y = source_points(grid, REFERENCE_CRS)
    direct = transformer(grid.crs, REFERENCE_CRS).transform(*grid.centres())
    cell = grid.posting_m  # 16 m: the lattice is within a thousandth of a cell
    assert np.abs(x - direct[0]).max() < 1e-3 * cell and np.abs(y - direct[1]).max() < 1e-3 * cell
