"""Saved ROIs of a pair: create, list, delete; windows checked inside each image; unknown
pairs and ROIs; ROIs kept through a rebuild of the pair table (which re-inserts pairs)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from browse_support import (  # noqa: F401
    _tiny_api,
    _tiny_catalog,
    _tiny_data_dir,
    _tiny_settings,  # (fixtures)
    first_pair,
)


def rois_url(pair_id: int) -> str:
    return f"/api/pairs/{pair_id}/rois"


def test_save_list_and_delete_rois(tiny_api: TestClient, tiny_catalog: Session):
    pair_id = first_pair(tiny_catalog).id
    assert tiny_api.get(rois_url(pair_id)).json() == []
    first = tiny_api.post(
        rois_url(pair_id), json={"name": "crater rim", "left_window": [10, 20, 100, 120]}
    )
    assert first.status_code == 201, first.text
    second = tiny_api.post(
        rois_url(pair_id),
        json={"name": "both", "left_window": [0, 0, 64, 64], "right_window": [5, 6, 70, 80]},
    )
    assert second.status_code == 201
    saved = first.json()
    assert saved["pair_id"] == pair_id and saved["name"] == "crater rim"
    assert saved["left_window"] == [10, 20, 100, 120] and saved["right_window"] is None
    created = datetime.fromisoformat(saved["created_at"])
    assert abs(created - datetime.now(UTC)) < timedelta(minutes=1)
    listed = tiny_api.get(rois_url(pair_id)).json()
    assert [roi["name"] for roi in listed] == ["crater rim", "both"]
    assert listed[1]["right_window"] == [5, 6, 70, 80]
    assert tiny_api.delete(f"{rois_url(pair_id)}/{saved['id']}").status_code == 204
    assert [roi["id"] for roi in tiny_api.get(rois_url(pair_id)).json()] == [second.json()["id"]]
    again = tiny_api.delete(f"{rois_url(pair_id)}/{saved['id']}")
    assert again.status_code == 404 and f"has no ROI {saved['id']}" in again.json()["detail"]


@pytest.mark.parametrize(
    ("body", "words"),
    [
        (
            {"name": "x", "left_window": [200, 0, 100, 10]},
            "left_window [200, 0, 100, 10] is outside the image (256 samples x 320 lines)",
        ),
        (
            {"name": "x", "left_window": [0, 0, 10, 10], "right_window": [0, 300, 10, 21]},
            "right_window [0, 300, 10, 21] is outside the image",
        ),
        ({"name": "x", "left_window": [0, 0, 10, 0]}, "has zero size"),
        ({"name": "", "left_window": [0, 0, 10, 10]}, "name"),
        ({"name": "x", "left_window": [0, 0, 10]}, "left_window"),
        ({"name": "x", "left_window": [0, 0, 10, 10], "colour": "red"}, "colour"),
    ],
)
def test_bad_rois_are_refused(tiny_api: TestClient, tiny_catalog: Session, body, words):
    pair_id = first_pair(tiny_catalog).id
    answer = tiny_api.post(rois_url(pair_id), json=body)
    assert answer.status_code == 422 and words in str(answer.json()["detail"])
    assert tiny_api.get(rois_url(pair_id)).json() == []


def test_rois_of_an_unknown_pair(tiny_api: TestClient):
    for answer in (
        tiny_api.get(rois_url(9999)),
        tiny_api.post(rois_url(9999), json={"name": "x", "left_window": [0, 0, 1, 1]}),
        tiny_api.delete(f"{rois_url(9999)}/1"),
    ):
        assert answer.status_code == 404 and "no pair 9999" in answer.json()["detail"]


def test_an_roi_belongs_to_its_pair(tiny_api: TestClient, tiny_catalog: Session):
    pairs = tiny_api.get("/api/pairs", params={"status": "all"}).json()["items"]
    one, other = pairs[0]["id"], pairs[1]["id"]
    roi = tiny_api.post(rois_url(one), json={"name": "a", "left_window": [0, 0, 8, 8]}).json()
    assert tiny_api.get(rois_url(other)).json() == []
    assert tiny_api.delete(f"{rois_url(other)}/{roi['id']}").status_code == 404


def test_rois_survive_a_rebuild_of_the_pair_table(tiny_api: TestClient, tiny_catalog: Session):
    pair_id = first_pair(tiny_catalog).id
    roi = tiny_api.post(
        rois_url(pair_id), json={"name": "kept", "left_window": [0, 0, 8, 8]}
    ).json()
    assert tiny_api.post("/api/pairs/rebuild").status_code == 200
    assert tiny_api.get(rois_url(pair_id)).json() == [roi]
