"""Cameras through the API: POST /api/ingest builds them from OHRC_KERNELS, the product
details show each camera's source, build report and geolocation check, a product without a
camera says how to give it one, and a job over it is refused (422) with that advice, while
a job over built cameras names their ISDs in its spec."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from datetime import timedelta
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from pipeline.formats.product import open_side
from server.api.app import create_app
from server.core.settings import Settings
from tests.conftest import ISD_START, ISD_STOP, KERNELS, MakeProduct
from tests.server.test_download_ingest import make_download

WINDOW = [0, 0, 32, 32]


@pytest.fixture
def api(settings: Settings, archive: Path, make_product: MakeProduct) -> Iterator[TestClient]:
    """The application with OHRC_KERNELS set, on an archive holding a download of the
    covered product, a second product the kernels cover and one they do not."""
    make_download(archive / "download", make_product)
    make_product(
        archive / "second",
        100,
        100,
        start=ISD_START + timedelta(seconds=2),
        stop=ISD_STOP,
        level="raw",
    )
    make_product(archive / "old", 20, 30)
    with TestClient(create_app(replace(settings, kernels=KERNELS, min_free_bytes=0))) as client:
        answer = client.post("/api/ingest", json={"paths": [str(archive)]})
        assert answer.status_code == 200, answer.text
        labels = [line for line in answer.json()["lines"] if line["kind"] == "label"]
        client.ids = {
            Path(line["path"]).relative_to(archive).parts[0]: line["product_id"] for line in labels
        }  # by folder: download, second, old
        yield client


def test_product_details_show_the_built_camera_and_its_check(api: TestClient, settings: Settings):
    product = api.get(f"/api/products/{api.ids['download']}").json()
    camera = product["camera"]
    assert (camera["source"], camera["status"]) == ("spice", "ok")
    assert camera["isd_path"] == str(settings.data_dir / "cameras" / f"{product['id']}_isd.json")
    assert camera["report"]["line_time_source"] == "label"
    assert camera["geolocation_points"] == 121 and camera["geolocation_max_m"] < 0.01
    assert camera["geolocation_median_m"] <= camera["geolocation_max_m"]
    assert set(product["ancillary"]) == {"oat", "oath", "grid", "browse"}
    assert product["camera_advice"] is None


def test_a_product_without_camera_says_how_to_get_one(api: TestClient):
    product = api.get(f"/api/products/{api.ids['old']}").json()
    assert product["camera"]["source"] == "label" and product["camera"]["isd_path"] is None
    assert "no position kernel" in product["camera"]["status"]
    assert product["camera"]["geolocation_points"] is None and product["ancillary"] is None
    advice = product["camera_advice"]
    assert f"ohrc camera {product['label_path']} --kernels DIR" in advice
    assert "ohrc ingest PATH --kernels DIR" in advice and ".oat" in advice


def test_a_job_over_a_product_without_camera_is_refused_with_the_advice(api: TestClient):
    answer = api.post(
        "/api/jobs",
        json={"left": api.ids["download"], "right": api.ids["old"], "left_window": WINDOW},
    )
    assert answer.status_code == 422
    error = answer.json()["detail"][0]
    assert error["loc"] == ["body", "right"]
    assert f"product {api.ids['old']} has no usable camera" in error["msg"]
    assert "ohrc ingest PATH --kernels DIR" in error["msg"]


def test_a_job_over_built_cameras_names_their_isds(api: TestClient, settings: Settings):
    answer = api.post(
        "/api/jobs",
        json={"left": api.ids["download"], "right": api.ids["second"], "left_window": WINDOW},
    )
    assert answer.status_code == 201, answer.text
    spec = answer.json()["spec"]
    for side in ("left", "right"):
        product = api.ids["download" if side == "left" else "second"]
        assert spec[f"{side}_camera"] == str(settings.data_dir / "cameras" / f"{product}_isd.json")
        assert open_side(spec, side).camera.isd.path == Path(spec[f"{side}_camera"])
