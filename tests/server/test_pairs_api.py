"""Stereo pairs in the catalog and the API: filled on ingest, one product at a time;
listing with filters, sorts and pages; one pair's explanation; criteria; bad input; the
``ohrc pairs`` command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from pipeline.geometry.geodesy import LonLatBox
from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.footprints import label_of, polar_track_views
from pipeline.synthetic.presets import tiny
from server.api.routers.pairs import PairQuery
from server.catalog.ingest import FileStamp, ProductFiles, fill_product, ingest_paths
from server.catalog.pair_listing import page_of_pairs
from server.catalog.pairs import rebuild_pairs, update_pairs_for
from server.cli import main
from server.core.models import Pair, Product, bbox_overlaps, utc_now
from server.core.settings import Settings, sqlite_url


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> tuple[Path, dict]:
    """The tiny synthetic archive (three images, three pairs over one site) and its manifest."""
    out = tmp_path_factory.mktemp("tiny_pairs_api")
    return out, build_archive(tiny(), out)


@pytest.fixture
def settings(tmp_path: Path, archive: Path, synthetic) -> Settings:
    """The shared settings, with the synthetic archive as a second archive root."""
    data_dir = tmp_path / "data"
    data_dir.mkdir()
    return Settings(
        data_dir=data_dir,
        database_url=sqlite_url(data_dir / "catalog.sqlite"),
        archive_roots=(archive, synthetic[0]),
    )


@pytest.fixture
def ingested(client: TestClient, synthetic) -> dict:
    """The synthetic archive ingested through the API; its manifest."""
    response = client.post("/api/ingest", json={"paths": [str(synthetic[0] / "archive")]})
    assert response.status_code == 200, response.text
    return synthetic[1]


def pairs(client: TestClient, **params) -> dict:
    response = client.get("/api/pairs", params=params)
    assert response.status_code == 200, response.text
    return response.json()


# --- filled on ingest ------------------------------------------------------------------------


def test_ingest_adds_pairs_one_product_at_a_time(session: Session, synthetic):
    out, manifest = synthetic
    labels = [out / image["label"] for image in manifest["images"]]
    counts = []
    for label in labels:
        ingest_paths(session, [label], [out])
        counts.append(session.scalar(select(func.count()).select_from(Pair)))
    assert counts == [0, 1, 3]
    incremental = {(p.left_id, p.right_id): p.b_over_h for p in session.scalars(select(Pair))}
    assert rebuild_pairs(session) == 3
    rebuilt = {(p.left_id, p.right_id): p.b_over_h for p in session.scalars(select(Pair))}
    assert rebuilt == pytest.approx(incremental)
    for truth in manifest["pairs"]:
        key = (truth["left"], truth["right"])
        assert rebuilt[key] == pytest.approx(truth["b_over_h"], abs=0.01)


def test_unchanged_reingest_keeps_the_pairs(session: Session, synthetic):
    out, _ = synthetic
    ingest_paths(session, [out / "archive"], [out])
    before = sorted(session.scalars(select(Pair.id)))
    report = ingest_paths(session, [out / "archive"], [out])
    assert {line.status for line in report.lines} == {"unchanged"}
    assert sorted(session.scalars(select(Pair.id))) == before


def test_pair_ids_survive_recomputation_and_are_never_reused(session: Session, synthetic):
    out, manifest = synthetic
    ingest_paths(session, [out / "archive"], [out])

    def ids() -> dict[tuple[str, str], int]:
        return {(p.left_id, p.right_id): p.id for p in session.scalars(select(Pair))}

    before = ids()
    rebuild_pairs(session)
    assert ids() == before
    product = session.get(Product, manifest["images"][0]["product_id"])
    footprint, box = product.footprint_geojson, (product.lon_min, product.lon_max)
    ring = json.loads(footprint)["coordinates"][0]
    product.footprint_geojson = json.dumps(
        {"type": "Polygon", "coordinates": [[[lon + 100.0, lat] for lon, lat in ring]]}
    )  # moved 100 deg east
    product.lon_min, product.lon_max = product.lon_min + 100, product.lon_max + 100
    update_pairs_for(session, product)
    session.commit()
    assert len(ids()) == 1
    product.footprint_geojson, (product.lon_min, product.lon_max) = footprint, box
    update_pairs_for(session, product)
    session.commit()
    restored = ids()
    assert restored.keys() == before.keys()
    assert all(restored[k] > max(before.values()) for k in before if product.id in k)


def test_products_without_an_isd_get_label_only_pairs(
    client: TestClient, archive: Path, make_product, fixtures_dir
):
    corners = [(-85.9, 34.33), (-85.93, 33.07), (-85.12, 30.21), (-85.1, 31.28)]
    shifted = [(lat + 0.01, lon + 0.05) for lat, lon in corners]
    far = [(lat, lon + 90.0) for lat, lon in corners]
    labels = [make_product(archive, 4, 5, corners=c) for c in (corners, shifted, far)]
    client.post("/api/ingest", json={"paths": [str(archive)]})
    listing = pairs(client, status="all")
    assert listing["total"] == 1
    (pair,) = listing["items"]
    assert {pair["left_id"], pair["right_id"]} == {labels[0].stem, labels[1].stem}
    assert pair["geometry_source"] == "label" and pair["b_over_h_error"] > 0
    assert any(flag.startswith("label-only geometry") for flag in pair["flags"])
    assert pairs(client, status="all", product=labels[2].stem)["total"] == 0


def test_the_real_fixtures_cross_but_are_rejected(
    client: TestClient, session: Session, fixtures_dir: Path
):
    ingest_paths(session, [fixtures_dir], [fixtures_dir])
    assert pairs(client)["total"] == 0
    (pair,) = pairs(client, status="rejected")["items"]
    assert pair["geometry_source"] == "label"
    assert pair["overlap_fraction"] == pytest.approx(0.23, abs=0.01)
    detail = client.get(f"/api/pairs/{pair['id']}").json()
    assert detail["rejections"][0] == "overlap 23 % below the minimum 30 %"


# --- listing ---------------------------------------------------------------------------------


def test_listing_filters_sorts_and_pages(client: TestClient, ingested):
    by_score = pairs(client)
    assert by_score["total"] == 3
    scores = [item["score"] for item in by_score["items"]]
    assert scores == sorted(scores, reverse=True)
    ascending = [i["b_over_h"] for i in pairs(client, sort="b_over_h")["items"]]
    assert ascending == sorted(ascending) and ascending[-1] == pytest.approx(0.67, abs=0.01)
    assert [i["b_over_h"] for i in pairs(client, sort="-b_over_h")["items"]] == ascending[::-1]
    assert pairs(client, b_over_h_max=0.6)["total"] == 2
    assert pairs(client, convergence_deg_min=30)["total"] == 1
    page = pairs(client, sort="b_over_h", limit=1, offset=1)
    assert page["total"] == 3 and page["items"][0]["b_over_h"] == ascending[1]
    first = ingested["images"][0]["product_id"]
    assert pairs(client, product=first)["total"] == 2
    assert pairs(client, bbox="24,-14,26,-12")["total"] == 3
    assert pairs(client, bbox="26,-14,30,-12")["total"] == 0
    assert pairs(client, status="rejected")["total"] == 0
    assert pairs(client, geometry_source="isd", recommended=True)["total"] == 3
    assert pairs(client, geometry_source="label")["total"] == 0


def test_pair_detail_explains_its_score(client: TestClient, ingested):
    best = pairs(client)["items"][0]
    detail = client.get(f"/api/pairs/{best['id']}").json()
    assert detail["score"] == pytest.approx(sum(t["contribution"] for t in detail["terms"]))
    terms = {t["name"]: t for t in detail["terms"]}
    assert terms["b_over_h"]["reason"] == (
        f"B/H {detail['b_over_h']:.2f} inside the recommended 0.3-0.9"
    )
    assert detail["rejections"] == [] and detail["flags"] == best["flags"]
    ring = np.array(detail["common_footprint"]["coordinates"][0])
    assert detail["common_footprint"]["type"] == "Polygon" and (ring[0] == ring[-1]).all()
    assert detail["lon_min"] <= detail["centroid_lon"] <= detail["lon_max"]
    assert ring[:, 1].min() == pytest.approx(detail["lat_min"])


def test_unknown_ids_give_404_with_the_id(client: TestClient, ingested):
    missing = client.get("/api/pairs/98765")
    assert missing.status_code == 404 and "98765" in missing.json()["detail"]
    unknown = client.get("/api/pairs", params={"product": "ch2_nothing"})
    assert unknown.status_code == 404 and "ch2_nothing" in unknown.json()["detail"]


@pytest.mark.parametrize(
    "params, field",
    [
        ({"b_over_h_min": "abc"}, "b_over_h_min"),
        ({"sort": "bogus"}, "sort"),
        ({"limit": "0"}, "limit"),
        ({"status": "maybe"}, "status"),
        ({"geometry_source": "gps"}, "geometry_source"),
        ({"nonsense": "1"}, "nonsense"),
        ({"offset": "-1"}, "offset"),
    ],
)
def test_invalid_filters_give_422_naming_the_field(client: TestClient, params, field):
    response = client.get("/api/pairs", params=params)
    assert response.status_code == 422
    assert [error["loc"] for error in response.json()["detail"]] == [["query", field]]


def test_a_bad_bbox_gives_422_naming_it(client: TestClient):
    response = client.get("/api/pairs", params={"bbox": "1,2"})
    assert response.status_code == 422 and "bbox '1,2' must be" in response.json()["detail"]


# --- criteria ------------------------------------------------------------------------------


def test_changed_criteria_rescore_every_pair(client: TestClient, ingested):
    before = {i["id"]: i["b_over_h"] for i in pairs(client)["items"]}
    seen = {i: client.get(f"/api/pairs/{i}").json()["rejections"] for i in before}  # kept
    changed = client.put(
        "/api/pairs/criteria", json={"b_over_h_max": 0.6, "recommended_b_over_h_max": 0.6}
    )
    assert changed.status_code == 200, changed.text
    assert changed.json()["counts"] == {"pairs": 3, "candidates": 2, "recommended": 2}
    assert changed.json()["criteria"]["b_over_h_max"] == 0.6
    (rejected,) = pairs(client, status="rejected")["items"]
    detail = client.get(f"/api/pairs/{rejected['id']}").json()
    assert detail["rejections"] == [f"B/H {rejected['b_over_h']:.2f} outside 0.2-0.6"]
    assert rejected["rejections"] == detail["rejections"] and seen[rejected["id"]] == []
    assert rejected["b_over_h"] == before[rejected["id"]]  # the geometry is kept
    assert client.get("/api/pairs/criteria").json() == changed.json()
    assert client.post("/api/pairs/rebuild").json() == {
        "pairs": 3,
        "candidates": 2,
        "recommended": 2,
    }


@pytest.mark.parametrize(
    "body, text",
    [
        ({"b_over_h_min": -1}, "b_over_h_min"),
        ({"bogus": 1}, "bogus"),
        ({"b_over_h_max": 0.1}, "b_over_h_max"),
    ],
)
def test_invalid_criteria_give_422_naming_the_field(client: TestClient, body, text):
    response = client.put("/api/pairs/criteria", json=body)
    assert response.status_code == 422 and text in json.dumps(response.json())


# --- the in-memory listing against SQL --------------------------------------------------------


def catalogue(session: Session, views) -> None:
    """Add label-only products for synthetic footprints, as ingest would record them."""
    for label in map(label_of, views):
        row = Product(id=label.product_id, ingested_at=utc_now())
        fill_product(
            row,
            label,
            ProductFiles(label.label_path, FileStamp(0, 0, "0" * 64), None, None, None, None),
        )
        session.add(row)
    session.commit()


def test_listing_boxes_agree_with_the_sql_seam_rule(session: Session):
    catalogue(session, polar_track_views(600, seed=8, polar_fraction=0.8, polar_spread_deg=3))
    assert rebuild_pairs(session) > 200
    rng = np.random.default_rng(8)
    for _ in range(40):
        lon_min, lon_max = rng.uniform(0, 360, 2)
        lat_min, lat_max = np.sort(rng.uniform(-90, 90, 2))
        box = LonLatBox(lon_min, lon_max, lat_min, lat_max)
        query = PairQuery(status="all", sort="id", limit=1000)
        total, rows = page_of_pairs(session, query, box)
        expected = sorted(session.scalars(select(Pair.id).where(bbox_overlaps(Pair, box))))
        assert total == len(expected) and [row.id for row in rows] == expected[:1000]


# --- the command line ----------------------------------------------------------------------


def test_ohrc_pairs_prints_the_geometry_table(synthetic, tmp_path: Path, capsys):
    out, manifest = synthetic
    data = ["--data-dir", str(tmp_path / "data")]
    assert main(["ingest", str(out / "archive"), *data]) == 0
    capsys.readouterr()
    assert main(["pairs", *data, "--site", "25,-13", "--top", "2"]) == 0
    header, *rows, summary = capsys.readouterr().out.splitlines()
    assert header.split()[:9] == [
        "LOCATION",
        "LEFT",
        "RIGHT",
        "B/H",
        "CONV",
        "APPROX",
        "DEM",
        "RES",
        "SCORE",
    ]
    assert len(rows) == 2 and rows[0].startswith("13.0S 25.0E") and summary == "2 of 3 pairs"
    assert main(["pairs", *data, "--json"]) == 0
    page = json.loads(capsys.readouterr().out)
    assert page["total"] == 3 and sorted(i["b_over_h"] for i in page["items"]) == pytest.approx(
        sorted(p["b_over_h"] for p in manifest["pairs"]), abs=0.01
    )
    assert main(["pairs", *data, "--site", "100,50"]) == 0
    assert capsys.readouterr().out.strip().endswith("no pairs")
    with pytest.raises(SystemExit) as exit_status:
        main(["pairs", *data, "--site", "east"])
    assert exit_status.value.code == 2 and "LON,LAT" in capsys.readouterr().err
