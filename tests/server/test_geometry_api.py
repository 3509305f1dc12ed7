"""The pair page's geometry endpoints: the proposed right window (as the crop stage
proposes it), the common footprint on both images (inside them, and round-tripping through
the cameras), the job estimate (scaling with area), the footprints GeoJSON, and the 4xx
answers, among them the window rule shared with job submission."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from shapely.geometry import Point, Polygon
from sqlalchemy.orm import Session

from browse_support import (  # noqa: F401
    _tiny_api,
    _tiny_catalog,
    _tiny_data_dir,
    _tiny_settings,  # (fixtures)
    first_pair,
    products_by_time,
)
from pipeline.formats.product import Product, Window
from pipeline.stages.crop import propose_right_window
from pipeline.stages.stereo import ALIGNMENTS, MATCHERS, SUBPIXEL
from server.api.app import create_app
from server.api.routers.footprints import feature_collection
from server.catalog.ingest import ingest_paths
from server.catalog.pair_geometry import matched_shift
from server.core.models import Product as ProductRow
from server.core.settings import Settings, sqlite_url
from server.jobs.estimate import (
    BUNDLE_SECONDS,
    CHAIN_SECONDS,
    MATCHER_MPX_S,
    MATCHING_PASSES,
    POINT_BYTES,
    STEREO_SHARE,
    SUBPIXEL_PASSES,
    TILE_WORKER_BYTES,
)


def pair_products(session: Session) -> tuple[int, Product, Product]:
    """The first pair's id and its two products opened with their cameras."""
    pair = first_pair(session)
    rows = [session.get(ProductRow, i) for i in (pair.left_id, pair.right_id)]
    return pair.id, *(Product.open(row.label_path) for row in rows)


# --- propose-window ---------------------------------------------------------------------------


def test_the_proposal_is_the_crop_stage_proposal(tiny_api: TestClient, tiny_catalog: Session):
    pair_id, left, right = pair_products(tiny_catalog)
    window = [32, 40, 192, 240]
    answer = tiny_api.post(f"/api/pairs/{pair_id}/propose-window", json={"left_window": window})
    assert answer.status_code == 200, answer.text
    expected = propose_right_window(left, right, Window(*window))
    body = answer.json()
    assert body["right_window"] == expected.window.as_list()
    assert body["projected_window"] == expected.from_cameras.as_list()
    assert body["score"] == pytest.approx(expected.score)
    assert body["method"] == "cameras+coarse-match" and expected.score >= 0.3
    x, y, w, h = body["right_window"]
    assert 0 <= x and 0 <= y and x + w <= right.label.samples and y + h <= right.label.lines
    whole = tiny_api.post(
        f"/api/pairs/{pair_id}/propose-window", json={"left_window": [0, 0, 256, 320]}
    ).json()
    assert whole["method"] == "cameras" and whole["score"] is None  # nothing left to search
    assert whole["right_window"] == whole["projected_window"]


@pytest.mark.parametrize(
    ("window", "words"),
    [
        (
            [0, 0, 257, 10],
            "left_window [0, 0, 257, 10] is outside the image (256 samples x 320 lines)",
        ),
        ([-1, 0, 10, 10], "is outside the image"),
        ([0, 0, 0, 10], "left_window [0, 0, 0, 10] has zero size"),
    ],
)
def test_a_window_outside_the_left_image_is_refused(
    tiny_api: TestClient, tiny_catalog: Session, window, words
):
    pair = first_pair(tiny_catalog)
    answer = tiny_api.post(f"/api/pairs/{pair.id}/propose-window", json={"left_window": window})
    assert answer.status_code == 422 and words in answer.json()["detail"]
    job = tiny_api.post("/api/jobs", json={"pair_id": pair.id, "left_window": window})
    assert job.status_code == 422 and job.json()["detail"][0]["msg"] == answer.json()["detail"]


def test_unknown_pairs_and_malformed_bodies(tiny_api: TestClient):
    for path in ("/api/pairs/9999/propose-window", "/api/pairs/9999/overlap"):
        call = tiny_api.get if path.endswith("overlap") else tiny_api.post
        kwargs = {} if path.endswith("overlap") else {"json": {"left_window": [0, 0, 8, 8]}}
        answer = call(path, **kwargs)
        assert answer.status_code == 404 and "no pair 9999" in answer.json()["detail"]
    answer = tiny_api.post("/api/pairs/1/propose-window", json={"left_window": [0, 0, 8]})
    assert answer.status_code == 422


@pytest.fixture
def cameraless_api(tmp_path: Path, tiny_archive: Path) -> TestClient:
    """The application on a copy of the tiny archive whose first product lost its camera."""
    copy = tmp_path / "copy"
    shutil.copytree(tiny_archive, copy)
    first = sorted(copy.rglob("*.json"))[0]
    first.unlink()
    data_dir = tmp_path / "data_copy"
    data_dir.mkdir()
    settings = Settings(
        data_dir=data_dir,
        database_url=sqlite_url(data_dir / "catalog.sqlite"),
        archive_roots=(copy,),
    )
    with TestClient(create_app(settings)) as api:
        assert api.post("/api/ingest", json={"paths": [str(copy)]}).status_code == 200
        api.lost = first.stem
        yield api


def test_a_pair_without_a_camera_has_no_geometry(cameraless_api: TestClient):
    pairs = cameraless_api.get(
        "/api/pairs", params={"status": "all", "product": cameraless_api.lost}
    ).json()
    pair_id = pairs["items"][0]["id"]
    for answer in (
        cameraless_api.post(
            f"/api/pairs/{pair_id}/propose-window", json={"left_window": [0, 0, 64, 64]}
        ),
        cameraless_api.get(f"/api/pairs/{pair_id}/overlap"),
    ):
        assert answer.status_code == 409
        assert "no usable camera: no camera file beside the label" in answer.json()["detail"]


# --- overlap ----------------------------------------------------------------------------------


def test_the_overlap_lies_inside_both_images_and_round_trips(
    tiny_api: TestClient, tiny_catalog: Session
):
    pair_id, left, right = pair_products(tiny_catalog)
    answer = tiny_api.get(f"/api/pairs/{pair_id}/overlap")
    assert answer.status_code == 200, answer.text
    rings = {side: np.array(answer.json()[side]) for side in ("left", "right")}
    assert len(rings["left"]) == len(rings["right"]) >= 8
    for side, product in (("left", left), ("right", right)):
        ring = rings[side]
        assert np.array_equal(ring[0], ring[-1])  # closed
        assert (ring >= -0.01).all()
        assert (ring[:, 0] <= product.label.samples + 0.01).all()
        assert (ring[:, 1] <= product.label.lines + 0.01).all()
    # Through the cameras once the right ring is moved back by the coarse match's shift.
    dx, dy = matched_shift(left, right)
    ground = right.camera.image_to_ground(rings["right"][:, 1] - dy, rings["right"][:, 0] - dx, 0.0)
    line, sample = left.camera.ground_to_image(ground)
    assert np.abs(np.column_stack([sample, line]) - rings["left"]).max() < 0.01
    area = 0.5 * abs(
        np.dot(rings["left"][:-1, 0], rings["left"][1:, 1])
        - np.dot(rings["left"][1:, 0], rings["left"][:-1, 1])
    )
    assert area > 0.05 * left.label.samples * left.label.lines


def test_the_overlap_outlines_where_the_left_image_sees_the_right_one(
    tiny_api: TestClient, tiny_catalog: Session
):
    pair_id, left, right = pair_products(tiny_catalog)
    ring = np.array(tiny_api.get(f"/api/pairs/{pair_id}/overlap").json()["left"])
    outline = Polygon(ring)
    rng = np.random.default_rng(5)
    samples = rng.uniform(0, left.label.samples, 300)
    lines = rng.uniform(0, left.label.lines, 300)
    line, sample = right.camera.ground_to_image(left.camera.image_to_ground(lines, samples))
    dx, dy = matched_shift(left, right)
    line, sample = line + dy, sample + dx
    seen = (sample > 0) & (sample < right.label.samples) & (line > 0) & (line < right.label.lines)
    inside = np.array([outline.buffer(0.5).contains(Point(s, v)) for s, v in zip(samples, lines)])
    strictly = np.array(
        [outline.buffer(-0.5).contains(Point(s, v)) for s, v in zip(samples, lines)]
    )
    assert seen.any() and not seen.all()
    assert (inside | ~seen).all() and (seen | ~strictly).all()


# --- estimate ---------------------------------------------------------------------------------


def estimate(api: TestClient, **body) -> dict:
    answer = api.post("/api/jobs/estimate", json=body)
    assert answer.status_code == 200, answer.text
    return answer.json()


def test_the_estimate_scales_with_the_window_area(tiny_api: TestClient):
    reference = estimate(tiny_api, left_window=[0, 0, 2048, 2048], alignment="epipolar")
    assert reference["seconds"] == pytest.approx(CHAIN_SECONDS, abs=0.1)
    assert reference["points"] == 2048 * 2048
    assert reference["dem_size"] == [2049, 2049]  # 0.25 m GSD at 0.25 m, plus the edge cell
    quarter = estimate(tiny_api, left_window=[0, 0, 1024, 1024], alignment="epipolar")
    scaled = CHAIN_SECONDS - BUNDLE_SECONDS  # bundle adjustment is counted once
    assert quarter["seconds"] == pytest.approx(BUNDLE_SECONDS + scaled / 4, abs=0.1)
    assert quarter["points"] * 4 == reference["points"]
    coarse = estimate(tiny_api, left_window=[0, 0, 2048, 2048], posting_m=1.0)
    assert coarse["dem_size"] == [513, 513]
    cells = 513 * 513
    assert coarse["output_bytes"] == int(cells * 13 * 4 / 3 + 2048**2 * POINT_BYTES)
    assert reference["output_bytes"] > coarse["output_bytes"]
    sgbm = estimate(tiny_api, left_window=[0, 0, 2048, 2048], matcher="sgbm")
    assert sgbm["seconds"] > reference["seconds"]
    # map-projected matching (the default) matches every tile twice: the stereo share
    # counts twice
    projected = estimate(tiny_api, left_window=[0, 0, 2048, 2048])
    assert projected["seconds"] == pytest.approx(CHAIN_SECONDS * (1 + STEREO_SHARE), abs=0.1)
    # a sub-pixel step adds the same time to a tile whatever the matcher and alignment: its
    # cost in NCC matches of the tile (one is STEREO_SHARE of the chain); sgbm takes none
    match = CHAIN_SECONDS * STEREO_SHARE
    for matcher, alignment in (("ncc", "mapproject"), ("ncc", "epipolar"), ("mgm", "epipolar")):
        window = {"left_window": [0, 0, 2048, 2048], "matcher": matcher, "alignment": alignment}
        plain, affine = (estimate(tiny_api, **window, subpixel=s) for s in ("parabola", "affine"))
        added = affine["seconds"] - plain["seconds"]
        assert added == pytest.approx(match * SUBPIXEL_PASSES["affine"], abs=0.15)
    assert estimate(tiny_api, left_window=[0, 0, 2048, 2048], matcher="sgbm", subpixel="affine")[
        "seconds"
    ] == pytest.approx(sgbm["seconds"], abs=0.1)
    wide_right = estimate(
        tiny_api,
        left_window=[0, 0, 1024, 1024],
        right_window=[0, 0, 2048, 2048],
        alignment="epipolar",
    )
    assert wide_right["seconds"] == pytest.approx(BUNDLE_SECONDS + scaled * 5 / 8, abs=0.1)
    tiny_window = estimate(tiny_api, left_window=[0, 0, 256, 256])
    assert tiny_window["seconds"] > BUNDLE_SECONDS
    # tiles bound the memory: a whole strip's window peaks as a 2048 px one does
    strip = estimate(tiny_api, left_window=[0, 0, 12000, 90000])
    assert strip["peak_memory_bytes"] == reference["peak_memory_bytes"] < 3 * 2**30
    large_tiles = estimate(tiny_api, left_window=[0, 0, 12000, 90000], tile_px=4096)
    assert large_tiles["peak_memory_bytes"] == 4 * TILE_WORKER_BYTES
    # tiles of 2048 px: 6 columns (the last 1760 px) by 44 rows (the last 1936 px)
    assert (reference["tiles"], strip["tiles"], large_tiles["tiles"]) == (1, 6 * 44, 3 * 22)
    # a remainder under a quarter tile joins its neighbour: 2048 + 400 px is one column
    assert estimate(tiny_api, left_window=[0, 0, 2448, 2048])["tiles"] == 1


def test_the_estimate_knows_every_matcher_alignment_and_subpixel_of_the_pipeline():
    assert set(MATCHER_MPX_S) == set(MATCHERS)
    assert set(MATCHING_PASSES) == set(ALIGNMENTS)
    assert set(SUBPIXEL_PASSES) == set(SUBPIXEL)


def test_the_estimate_uses_the_pair_and_checks_its_windows(
    tiny_api: TestClient, tiny_catalog: Session
):
    pair = first_pair(tiny_catalog)
    body = estimate(tiny_api, left_window=[0, 0, 256, 320], pair_id=pair.id)
    posting = max(pair.gsd1_m, pair.gsd2_m)
    assert body["dem_size"] == [
        int(np.ceil(256 * pair.gsd1_m / posting)) + 1,
        int(np.ceil(320 * pair.gsd1_m / posting)) + 1,
    ]
    for request, status, words in (
        ({"left_window": [0, 0, 300, 10], "pair_id": pair.id}, 422, "outside the image"),
        (
            {"left_window": [0, 0, 10, 10], "right_window": [250, 0, 10, 10], "pair_id": pair.id},
            422,
            "right_window [250, 0, 10, 10] is outside",
        ),
        ({"left_window": [0, 0, 0, 10]}, 422, "has zero size"),
        ({"left_window": [0, 0, 10, 10], "pair_id": 9999}, 404, "no pair 9999"),
        ({"left_window": [0, 0, 10, 10], "matcher": "bm"}, 422, "matcher"),
        ({"left_window": [0, 0, 10, 10], "posting_m": 0}, 422, "posting_m"),
    ):
        answer = tiny_api.post("/api/jobs/estimate", json=request)
        assert answer.status_code == status and words in str(answer.json()["detail"])


# --- footprints -------------------------------------------------------------------------------


def test_footprints_are_one_feature_per_product(
    tiny_api: TestClient, tiny_catalog: Session, make_product, tiny_settings: Settings
):
    answer = tiny_api.get("/api/footprints")
    assert answer.status_code == 200
    assert answer.headers["content-type"] == "application/geo+json"
    collection = answer.json()
    rows = products_by_time(tiny_catalog)
    assert collection["type"] == "FeatureCollection"
    assert [f["id"] for f in collection["features"]] == [row.id for row in rows]
    for feature, row in zip(collection["features"], rows):
        product = tiny_api.get(f"/api/products/{row.id}").json()
        assert feature["geometry"] == product["footprint"]
        assert feature["properties"] == {
            name: product[name]
            for name in (
                "id",
                "processing_level",
                "start_utc",
                "sun_elevation_deg",
                "sun_azimuth_deg",
                "pixel_resolution_m",
                "orbit_number",
            )
        }
    etag = answer.headers["etag"]
    assert tiny_api.get("/api/footprints", headers={"If-None-Match": etag}).status_code == 304
    label = make_product(tiny_settings.archive_roots[0], lines=16, samples=16)
    tiny_api.post("/api/ingest", json={"paths": [str(label)]})
    changed = tiny_api.get("/api/footprints", headers={"If-None-Match": etag})
    assert changed.status_code == 200 and len(changed.json()["features"]) == len(rows) + 1
    assert json.loads(changed.content)["features"][-1]["properties"]["id"] == label.stem


def test_the_database_writes_the_same_features_as_python(
    tiny_catalog: Session, make_product, tiny_settings: Settings
):
    make_product(tiny_settings.archive_roots[0], lines=16, samples=16, sun_elevation=12.5)
    ingest_paths(tiny_catalog, [tiny_settings.archive_roots[0]], tiny_settings.allowed_roots)
    written, formatted = (
        json.loads(feature_collection(tiny_catalog, in_database=flag)) for flag in (True, False)
    )
    assert len(written["features"]) == 4
    assert written == formatted
