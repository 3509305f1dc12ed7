"""The viser 3D view: a real viser server on a free port, loaded through the API; the scene
it holds (the mesh in its GLB, texture, reference surface, profile polylines, cameras), and
a screenshot of the viser client in Debian's Chromium showing a rendered scene."""

from __future__ import annotations

import dataclasses
import io
import json
import socket
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh
from fastapi.testclient import TestClient
from PIL import Image
from sqlalchemy.orm import Session

from pipeline.formats.product import Product
from pipeline.geometry.geodesy import local_crs, xyz_to_lonlat
from review_support import JobDem, dem_grid, make_job_dem, waves
from server.api.app import create_app
from server.core.settings import Settings
from server.review.scene import NO_DIFFERENCE_GREY, mesh_shape
from server.review.view3d import listen_host

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
]
SCREENSHOTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "screenshots"
LINE = [[-120.0, 50.0], [0.0, -60.0], [130.0, 30.0]]
BUDGET = 20_000


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def viewer_client(settings: Settings) -> Iterator[TestClient]:
    """The app with its viser view on a free loopback port (stopped with the app)."""
    app = create_app(dataclasses.replace(settings, viser_port=free_port()))
    with TestClient(app) as client:
        yield client
    assert getattr(app.state, "view3d", None) is None or app.state.view3d._server is None


@pytest.fixture
def job(viewer_client: TestClient, session: Session, settings: Settings, archive: Path) -> JobDem:
    voids = np.zeros((200, 300), bool)
    voids[:, :30] = True  # a void strip on the west side
    job = make_job_dem(
        viewer_client,
        session,
        settings.data_dir,
        archive,
        voids=voids,
        reference_surface=lambda x, y: waves(x, y) - 0.01 * x,
    )
    answer = viewer_client.post(
        f"/api/dems/{job.dem_id}/profiles", json={"name": "traverse", "line": LINE}
    )
    assert answer.status_code == 201
    return job


def glb_mesh(handle) -> trimesh.Trimesh:
    """The mesh a viser GLB node holds, decoded from the bytes viser sends."""
    scene = trimesh.load(io.BytesIO(handle.glb_data), file_type="glb")
    return next(iter(scene.geometry.values()))


def test_scene_holds_the_mesh_texture_reference_and_profiles(
    viewer_client: TestClient, job: JobDem
):
    answer = viewer_client.post(
        f"/api/dems/{job.dem_id}/view3d", json={"triangle_budget": BUDGET, "exaggeration": 2.0}
    )
    assert answer.status_code == 200, answer.text
    shown = answer.json()
    viewer = viewer_client.app.state.view3d
    port = viewer.server().get_port()
    assert shown["url"] == f"http://127.0.0.1:{port}/"
    assert 0.8 * BUDGET < shown["faces"] <= BUDGET
    assert shown["texture_size"] == [300, 200]  # the DEM is smaller than the texture cap
    assert (shown["reference"], shown["profiles"], shown["cameras"]) == (True, 1, 0)
    assert shown["notes"] and "cameras not shown" in shown["notes"][0]
    mesh = glb_mesh(viewer.handles["dem"])
    assert (len(mesh.vertices), len(mesh.faces)) == (shown["vertices"], shown["faces"])
    texture = mesh.visual.material.baseColorTexture
    assert texture.size == (300, 200)
    extent = mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)
    rows, cols = 200 * np.sqrt(BUDGET / 120_000), 300 * np.sqrt(BUDGET / 120_000)
    assert extent[0] == pytest.approx(270 - 300 / cols, rel=0.05)  # void strip left out
    assert extent[1] == pytest.approx(200 - 200 / rows, rel=0.05)
    assert tuple(viewer.handles["dem"].scale) == (1.0, 1.0, 2.0)
    reference = glb_mesh(viewer.handles["reference"])
    assert len(reference.vertices) > len(mesh.vertices)  # the NAC has no void strip
    assert viewer.handles["reference"].visible is False
    colours = np.asarray(reference.visual.material.baseColorTexture.convert("RGB"), int)
    rows, cols = mesh_shape(300, 200, BUDGET)
    assert colours.shape == (rows, cols, 3)
    middle = rows // 2  # DEM - NAC = 0.01 x: blue in the west, red in the east
    assert np.abs(colours[middle, 2] - NO_DIFFERENCE_GREY).max() <= 8  # under the void; JPEG
    assert colours[middle, cols // 5, 2] > colours[middle, cols // 5, 0] + 50
    assert colours[middle, -1, 0] > colours[middle, -1, 2] + 50
    profile = viewer.handles["profile:0"]
    assert profile.points.shape[1:] == (2, 3) and len(profile.points) > 100
    assert np.isfinite(profile.points).all()
    assert tuple(profile.scale) == (1.0, 1.0, 2.0)


def test_budget_and_texture_are_checked(viewer_client: TestClient, job: JobDem, settings: Settings):
    base = f"/api/dems/{job.dem_id}/view3d"
    assert viewer_client.post(base, json={"triangle_budget": 1}).status_code == 422
    assert viewer_client.post(base, json={"texture": "photo"}).status_code == 422
    ortho = viewer_client.post(base, json={"texture": "ortho"})
    assert ortho.status_code == 422 and "no ortho image" in ortho.json()["detail"]
    small = viewer_client.post(base, json={"triangle_budget": 200})
    assert small.status_code == 200 and small.json()["faces"] <= 200


def test_cameras_of_a_job_over_the_tiny_archive(
    viewer_client: TestClient,
    session: Session,
    settings: Settings,
    archive: Path,
    tiny_archive: Path,
):
    labels = sorted(tiny_archive.rglob("*.xml"))[:2]
    camera = Product.open(labels[0]).camera
    lon, lat, _ = xyz_to_lonlat(camera.image_to_ground([160.0], [128.0], 0.0)[0])
    grid = dem_grid(shape=(100, 100), origin=(-50.0, 50.0), crs=local_crs(float(lon), float(lat)))
    job = make_job_dem(
        viewer_client,
        session,
        settings.data_dir,
        archive,
        grid=grid,
        surface=lambda x, y: waves(x, y) + 1500.0,
    )  # about the site's height
    spec_path = settings.data_dir / "jobs" / job.job_id / "job.json"
    spec = {
        "left": str(labels[0]),
        "right": str(labels[1]),
        "left_window": [0, 0, 256, 320],
        "right_window": [0, 0, 256, 320],
    }
    spec_path.write_text(json.dumps(spec))
    answer = viewer_client.post(f"/api/dems/{job.dem_id}/view3d", json={})
    assert answer.status_code == 200 and answer.json()["cameras"] == 0  # outside the roots
    assert any("leads outside the archive roots" in note for note in answer.json()["notes"])
    viewer_client.app.state.settings = replace(settings, archive_roots=(archive, tiny_archive))
    answer = viewer_client.post(f"/api/dems/{job.dem_id}/view3d", json={})
    assert answer.status_code == 200, answer.text
    assert answer.json()["cameras"] == 2
    handles = viewer_client.app.state.view3d.handles
    for name in ("left", "right"):
        positions = handles[f"camera:{name}"].points
        looks = handles[f"look:{name}"].points
        assert positions.shape == (5, 3) and handles[f"camera:{name}"].visible is False
        assert (90e3 < positions[:, 2]).all() and (positions[:, 2] < 110e3).all()
        assert np.allclose(looks[:, 0], positions, atol=1.0)
        ground = looks[:, 1]
        assert np.abs(ground[:, 2] - ground[0, 2]).max() < 1.0  # on the median height
        assert np.hypot(ground[:, 0], ground[:, 1]).max() < 100.0  # over the DEM


def test_listen_host_keeps_viser_on_loopback_behind_tokens(settings: Settings):
    token = ("x" * 32,)
    assert listen_host(settings) == "127.0.0.1"
    assert (
        listen_host(dataclasses.replace(settings, host="0.0.0.0", api_tokens=token)) == "127.0.0.1"
    )
    assert (
        listen_host(
            dataclasses.replace(settings, host="0.0.0.0", api_tokens=token, viser_host="0.0.0.0")
        )
        == "0.0.0.0"
    )
    assert listen_host(dataclasses.replace(settings, host="::1")) == "::1"


def test_viser_client_renders_the_scene(viewer_client: TestClient, job: JobDem):
    if not CHROMIUM.exists():
        pytest.fail(f"{CHROMIUM} is missing: run `make test`, which installs Debian's chromium")
    from playwright.sync_api import sync_playwright

    url = viewer_client.post(
        f"/api/dems/{job.dem_id}/view3d", json={"triangle_budget": BUDGET, "exaggeration": 3.0}
    ).json()["url"]
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / "view3d.png"
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1100, "height": 750})
            page.goto(url)
            page.get_by_text("Vertical exaggeration").wait_for(timeout=30_000)
            page.get_by_text("traverse").first.wait_for(timeout=30_000)
            page.wait_for_timeout(3000)  # meshes decoded and drawn
            page.screenshot(path=str(path))
        finally:
            browser.close()
    pixels = np.asarray(Image.open(path).convert("L"), dtype=np.float64)
    scene = pixels[200:700, 50:600]  # left of the GUI panel, below the notifications
    assert scene.std() > 20
    assert len(np.unique(scene.astype(int))) > 50
