"""REST API on a real SQLite catalog: product filters and pagination, ingest, health, web."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from tests.conftest import MakeProduct

SEAM = [(11.0, 359.8), (11.0, 0.2), (10.0, 0.2), (10.0, 359.8)]
EQUATORIAL = [(11.0, 100.0), (11.0, 101.0), (10.0, 101.0), (10.0, 100.0)]
T0 = datetime(2024, 1, 1, tzinfo=UTC)


@pytest.fixture
def catalog(client: TestClient, archive: Path, make_product: MakeProduct) -> dict[str, str]:
    """Three products: south polar (fixture corners), across the seam, equatorial raw."""
    labels = {
        "polar": make_product(archive, 4, 5, start=T0.replace(month=3), sun_elevation=2.0),
        "seam": make_product(
            archive, 4, 5, start=T0.replace(month=4), corners=SEAM, sun_elevation=5.0
        ),
        "equatorial": make_product(
            archive,
            4,
            5,
            start=T0.replace(month=5),
            level="raw",
            corners=EQUATORIAL,
            sun_elevation=20.0,
        ),
    }
    response = client.post("/api/ingest", json={"paths": [str(archive)]})
    assert response.status_code == 200, response.text
    assert response.json()["counts"] == {"added": 6}
    return {name: label.stem for name, label in labels.items()}


def ids(client: TestClient, **params) -> list[str]:
    response = client.get("/api/products", params=params)
    assert response.status_code == 200, response.text
    return [item["id"] for item in response.json()["items"]]


@pytest.mark.parametrize(
    "bbox, expected",
    [
        ("0,-90,360,90", ["polar", "seam", "equatorial"]),
        ("359,9,1,12", ["seam"]),  # query across the seam
        ("0,9,0.5,12", ["seam"]),  # east half of the seam footprint
        ("359.5,9,360,12", ["seam"]),  # west half
        ("350,9,359.5,12", []),  # just west of it
        ("1,9,99,12", []),  # between seam and equatorial
        ("300,-90,50,12", ["polar", "seam"]),  # wide query across the seam
        ("100.5,10.5,200,20", ["equatorial"]),
        ("30,-86,35,-85", ["polar"]),
    ],
)
def test_bbox_filter_honours_the_seam(client: TestClient, catalog, bbox, expected):
    assert ids(client, bbox=bbox) == [catalog[name] for name in expected]


def test_seam_footprint_is_stored_wrapped(client: TestClient, catalog):
    product = client.get(f"/api/products/{catalog['seam']}").json()
    assert (product["lon_min"], product["lon_max"]) == (359.8, 0.2)
    ring = product["footprint"]["coordinates"][0]
    assert [lon for lon, _ in ring] == pytest.approx([359.8, 360.2, 360.2, 359.8, 359.8])


def test_filters_by_time_level_and_sun(client: TestClient, catalog):
    assert ids(client, start="2024-03-15T00:00:00Z", end="2024-04-15T00:00:00") == [catalog["seam"]]
    assert ids(client, processing_level="raw") == [catalog["equatorial"]]
    assert ids(client, processing_level="calibrated") == [catalog["polar"], catalog["seam"]]
    assert ids(client, sun_elevation_min=4, sun_elevation_max=25) == [
        catalog["seam"],
        catalog["equatorial"],
    ]


def test_pagination_reports_the_total(client: TestClient, catalog):
    first = client.get("/api/products", params={"limit": 2}).json()
    second = client.get("/api/products", params={"limit": 2, "offset": 2}).json()
    assert (first["total"], len(first["items"]), second["total"], len(second["items"])) == (
        3,
        2,
        3,
        1,
    )
    assert [i["id"] for i in first["items"] + second["items"]] == list(catalog.values())
    filtered = client.get("/api/products", params={"limit": 1, "processing_level": "calibrated"})
    assert filtered.json()["total"] == 2


def test_product_detail_and_unknown_id(client: TestClient, catalog):
    product = client.get(f"/api/products/{catalog['polar']}").json()
    assert product["image_status"] == "ok" and product["camera"]["source"] == "label"
    assert "ohrc ingest PATH --kernels DIR" in product["camera_advice"]
    assert product["processing_level"] == "calibrated" and product["lines"] == 4
    assert product["start_utc"].startswith("2024-03-01T00:00:00")
    missing = client.get("/api/products/ch2_ohr_ncp_20990101T0000000000_d_img_d18")
    assert missing.status_code == 404
    assert "no product 'ch2_ohr_ncp_20990101T0000000000_d_img_d18'" in missing.json()["detail"]


@pytest.mark.parametrize("bbox", ["1,2,3", "10,20,5,10", "-5,0,5,1", "a,b,c,d"])
def test_malformed_bbox_is_refused(client: TestClient, bbox: str):
    response = client.get("/api/products", params={"bbox": bbox})
    assert response.status_code == 422
    assert "lon_min,lat_min,lon_max,lat_max" in response.json()["detail"]


def test_ingest_refuses_paths_outside_the_roots(client: TestClient, tmp_path: Path, archive: Path):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    response = client.post("/api/ingest", json={"paths": [str(outside)]})
    assert response.status_code == 400
    assert "outside the archive roots" in response.json()["detail"]
    response = client.post("/api/ingest", json={"paths": [str(archive / "absent")]})
    assert response.status_code == 400
    assert "no such file or folder" in response.json()["detail"]


def test_ingest_reports_bad_files_by_name(client: TestClient, archive: Path):
    (archive / "broken.xml").write_text("<oops")
    line = client.post("/api/ingest", json={"paths": [str(archive)]}).json()["lines"][0]
    assert (Path(line["path"]).name, line["kind"], line["status"]) == (
        "broken.xml",
        "label",
        "error",
    )
    assert "malformed XML" in line["message"]


def test_health_docs_and_web_page(client: TestClient, catalog):
    health = client.get("/api/health").json()
    assert health["status"] == "ok" and health["products"] == 3
    assert client.get("/docs").status_code == 200
    page = client.get("/")
    assert page.status_code == 200 and "OHRC DEM Studio" in page.text
    assert "/api/products" in page.text
