"""Heights under the maps' cursor: a DEM's height at a lon/lat (a tilted plane, which
bilinear sampling reproduces exactly), the catalogued NAC DTMs' (finest first, a file that
now leads outside the allowed folders skipped), an image position taken to the ground
through its camera and onto the NAC DTM (it projects back onto the same pixel), and the
422s of points off the sphere's ranges or not finite."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
from fastapi.testclient import TestClient
from pyproj import Transformer
from sqlalchemy.orm import Session

from browse_support import (  # noqa: F401
    _tiny_api,
    _tiny_catalog,
    _tiny_data_dir,
    _tiny_settings,  # (fixtures)
    products_by_time,
)
from pipeline.formats.product import Product
from pipeline.geometry.geodesy import lonlat_to_xyz
from review_support import DEM_CRS, dem_grid, ingest, write_reference, write_surface
from server.core.settings import Settings

LONLAT = "+proj=longlat +R=1737400 +no_defs"
GRADIENT = (0.3, -0.4)
"""dz/dx, dz/dy of the test plane in the DEM's map (m per m)."""


def plane(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return -800.0 + GRADIENT[0] * x + GRADIENT[1] * y


def lonlat_of(x: float, y: float, crs: str = DEM_CRS) -> tuple[float, float]:
    """Lon (0..360 east) and lat (deg) of a map point of ``crs``."""
    lon, lat = Transformer.from_crs(crs, LONLAT, always_xy=True).transform(x, y)
    return lon % 360.0, lat


def bilinear_at(path: Path, lon: float, lat: float) -> float:
    """The raster's value at (lon, lat) by bilinear interpolation between its four
    surrounding cell centres, read and computed here."""
    with rasterio.open(path) as src:
        x, y = Transformer.from_crs(LONLAT, src.crs, always_xy=True).transform(lon, lat)
        col, row = ~src.transform @ (x, y)
        c, r = int(np.floor(col - 0.5)), int(np.floor(row - 0.5))
        block = src.read(1, window=((r, r + 2), (c, c + 2))).astype(float)
    fc, fr = col - 0.5 - c, row - 0.5 - r
    top = block[0, 0] * (1 - fc) + block[0, 1] * fc
    bottom = block[1, 0] * (1 - fc) + block[1, 1] * fc
    return float(top * (1 - fr) + bottom * fr)


@pytest.fixture
def plane_mosaic(settings: Settings) -> str:
    write_surface(settings.data_dir / "mosaics" / "plane.tif", plane, dem_grid())
    return "mosaic:plane"


def test_a_dems_height_is_its_raster_at_the_point(client: TestClient, plane_mosaic: str):
    x, y = 12.3, -45.6
    lon, lat = lonlat_of(x, y)
    answer = client.get(f"/api/dems/{plane_mosaic}/height", params={"lon": lon, "lat": lat})
    assert answer.status_code == 200, answer.text
    body = answer.json()
    assert body["height_m"] == pytest.approx(plane(x, y), abs=1e-4)  # float32 cells
    assert body["source"] == "mosaic plane" and body["source_id"] == plane_mosaic
    assert body["lon"] == pytest.approx(lon) and body["lat"] == pytest.approx(lat)
    west = client.get(f"/api/dems/{plane_mosaic}/height", params={"lon": lon - 360, "lat": lat})
    assert west.json()["height_m"] == pytest.approx(body["height_m"])  # any wrap
    off = client.get(f"/api/dems/{plane_mosaic}/height", params={"lon": lon + 1, "lat": lat})
    assert off.status_code == 200
    assert off.json() | {"lon": None} == {
        "lon": None,
        "lat": pytest.approx(lat),
        "height_m": None,
        "source": None,
        "source_id": None,
    }
    assert (
        client.get("/api/dems/mosaic:none/height", params={"lon": 0, "lat": 0}).status_code == 404
    )


@pytest.mark.parametrize(
    "query",
    [
        {"lon": 25, "lat": 90.5},
        {"lon": 25, "lat": -91},
        {"lon": "nan", "lat": 0},
        {"lon": 25, "lat": "inf"},
        {"lon": 800, "lat": 0},
        {"lon": 25},
        {"lon": 25, "lat": 0, "height": 3},
    ],
)
def test_points_off_the_sphere_or_not_finite_are_refused(
    client: TestClient, plane_mosaic: str, query: dict
):
    for path in (f"/api/dems/{plane_mosaic}/height", "/api/reference-dtms/height"):
        answer = client.get(path, params=query)
        assert answer.status_code == 422, (path, query, answer.text)


def test_the_finest_covering_reference_dtm_answers(
    client: TestClient, archive: Path, tmp_path: Path
):
    grid = dem_grid()
    fine = write_reference(archive / "fine.tif", plane, grid, posting=1.0)
    coarse = write_reference(
        archive / "coarse.tif", lambda x, y: plane(x, y) + 100.0, grid, posting=5.0
    )
    fine_id, coarse_id = ingest(client, fine), ingest(client, coarse)
    lon, lat = lonlat_of(-20.0, 30.0)
    answer = client.get("/api/reference-dtms/height", params={"lon": lon, "lat": lat}).json()
    assert answer["source"] == "fine.tif" and answer["source_id"] == fine_id
    assert answer["height_m"] == pytest.approx(bilinear_at(fine, lon, lat), abs=1e-4)
    assert answer["height_m"] == pytest.approx(plane(-20.0, 30.0), abs=1e-3)

    # The fine DTM's file now a link to a file outside the archive: it is not read.
    outside = tmp_path / "outside.tif"
    fine.rename(outside)
    fine.symlink_to(outside)
    answer = client.get("/api/reference-dtms/height", params={"lon": lon, "lat": lat}).json()
    assert answer["source_id"] == coarse_id
    assert answer["height_m"] == pytest.approx(bilinear_at(coarse, lon, lat), abs=1e-4)

    far = client.get("/api/reference-dtms/height", params={"lon": lon + 10, "lat": lat}).json()
    assert far["height_m"] is None and far["source"] is None


def test_an_image_position_lands_on_the_nac_dtm(
    tiny_api: TestClient, tiny_catalog: Session, archive: Path
):
    row = products_by_time(tiny_catalog)[0]
    product = Product.open(row.label_path)
    x, y = 100.5, 150.25
    bare = tiny_api.get(f"/api/products/{row.id}/ground", params={"x": x, "y": y})
    assert bare.status_code == 200, bare.text
    bare = bare.json()  # the tiny NAC lies off this pixel's ground: the sphere's point
    line, sample = product.camera.ground_to_image(lonlat_to_xyz(bare["lon"], bare["lat"])[None])
    assert bare["height_m"] is None and (sample[0], line[0]) == pytest.approx((x, y), abs=0.01)

    # A NAC DTM there, a slope 300 m above the sphere: the ray meets it.
    lon, lat = bare["lon"], bare["lat"]
    crs = f"+proj=eqc +lat_ts={lat} +lat_0={lat} +lon_0={lon} +R=1737400 +units=m +no_defs"
    dtm = write_surface(
        archive / "slope.tif",
        lambda e, n: 300.0 + 0.2 * e - 0.1 * n,
        dem_grid((500, 500), 2.0, (-500.0, 500.0), crs),
    )
    dtm_id = ingest(tiny_api, dtm)
    ground = tiny_api.get(f"/api/products/{row.id}/ground", params={"x": x, "y": y}).json()
    assert ground["source"] == "slope.tif" and ground["source_id"] == dtm_id
    assert ground["height_m"] == pytest.approx(
        bilinear_at(dtm, ground["lon"], ground["lat"]), abs=0.02
    )
    xyz = lonlat_to_xyz(ground["lon"], ground["lat"], ground["height_m"])
    line, sample = product.camera.ground_to_image(xyz[None])
    assert (sample[0], line[0]) == pytest.approx((x, y), abs=0.01)
    assert abs(ground["lon"] - bare["lon"]) + abs(ground["lat"] - bare["lat"]) > 1e-6


@pytest.mark.parametrize(
    ("query", "status"),
    [
        ({"x": 257, "y": 10}, 422),
        ({"x": 10, "y": 321}, 422),
        ({"x": -1, "y": 0}, 422),
        ({"x": "nan", "y": 0}, 422),
        ({"x": 1}, 422),
    ],
)
def test_positions_off_the_image_are_refused(
    tiny_api: TestClient, tiny_catalog: Session, query: dict, status: int
):
    row = products_by_time(tiny_catalog)[0]
    assert tiny_api.get(f"/api/products/{row.id}/ground", params=query).status_code == status
    unknown = tiny_api.get("/api/products/nothing/ground", params={"x": 1, "y": 1})
    assert unknown.status_code == 404


def test_an_images_ground_lattice_projects_back_onto_its_positions(
    tiny_api: TestClient, tiny_catalog: Session
):
    row = products_by_time(tiny_catalog)[0]
    product = Product.open(row.label_path)
    answer = tiny_api.get(f"/api/products/{row.id}/ground-grid", params={"size": 5})
    assert answer.status_code == 200, answer.text
    grid = answer.json()
    assert grid["size"] == 5 and grid["height_m"] == 0.0 and grid["source"] is None
    lonlat = np.array(grid["lonlat"])
    assert lonlat.shape == (5, 5, 2)
    xyz = lonlat_to_xyz(lonlat[..., 0].ravel(), lonlat[..., 1].ravel(), 0.0)
    line, sample = product.camera.ground_to_image(xyz)
    fraction = np.linspace(0.0, 1.0, 5)
    rows, columns = np.meshgrid(fraction * row.lines, fraction * row.samples, indexing="ij")
    assert np.abs(line - rows.ravel()).max() < 0.01
    assert np.abs(sample - columns.ravel()).max() < 0.01
    # The supplied camera puts the image away from its label's footprint (the synthetic
    # labels give the true corners; the cameras are off by 300 to 2000 m): said in metres.
    ring = np.array(json.loads(row.footprint_geojson)["coordinates"][0][:4])
    corners = lonlat[[0, 0, -1, -1], [0, -1, -1, 0]].reshape(-1, 2)
    apart = np.linalg.norm(
        lonlat_to_xyz(*corners.T, 0.0) - lonlat_to_xyz(*ring.T, 0.0), axis=-1
    ).mean()
    assert 200.0 < grid["footprint_offset_m"] == pytest.approx(apart, rel=1e-6)


def test_a_ground_lattice_needs_a_known_product_and_a_size_in_range(
    tiny_api: TestClient, tiny_catalog: Session
):
    row = products_by_time(tiny_catalog)[0]
    for size in (1, 66, "x"):
        query = {"size": size}
        assert tiny_api.get(f"/api/products/{row.id}/ground-grid", params=query).status_code == 422
    assert tiny_api.get("/api/products/nothing/ground-grid").status_code == 404
