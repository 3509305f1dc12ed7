"""Safe file serving: user-supplied paths resolve inside the archive roots and the data
directory only. Traversal with ``../``, absolute paths, URL-encoded and double-encoded
traversal, NUL bytes, symbolic links pointing outside and overlong names are refused with
a 4xx by the artifact, log, ingest, reference-DTM and tile endpoints, through a real
uvicorn server (real percent-decoding) and the test client, and nothing outside is read:
image tiles come only from the image beside its label, never through a link or a label's
``../`` file name, and browse pyramid files that are links leading out are refused."""

from __future__ import annotations

import hashlib
import shutil
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import httpx
import pytest
import uvicorn
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session

from jobs_support import QUICK_ENV, WINDOW, api_state, product_ids
from server.api.app import create_app
from server.catalog.browse import browse_folder
from server.catalog.ingest import ingest_paths
from server.core.models import ReferenceDtm
from server.core.paths import (
    MAX_COMPONENT_BYTES,
    MAX_PATH_BYTES,
    PathRefused,
    check_path_text,
    resolve_inside,
    resolve_relative,
)
from server.core.settings import JobSettings, Settings
from server.jobs import queue
from server.jobs.files import job_folder
from server.jobs.worker import embedded_worker

SECRET = "TOP-SECRET-0f3c9a"


@contextmanager
def live_server(app: FastAPI) -> Iterator[str]:
    """The app served by uvicorn on a free loopback port (in a thread); its base URL."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="error"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        assert time.monotonic() < deadline and thread.is_alive(), "uvicorn did not start"
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(10)


@pytest.fixture
def outside(tmp_path: Path) -> Path:
    """A folder outside every root, holding a secret file."""
    folder = tmp_path / "outside"
    folder.mkdir()
    (folder / "secret.txt").write_text(SECRET)
    return folder


@pytest.fixture
def job_dir(session: Session, settings: Settings, outside: Path) -> Path:
    """A queued job whose folder holds a finished file, a link to the secret, a link to the
    outside folder and a log that is a link to the secret."""
    job = queue.submit(session, {"left_window": WINDOW}, "left", "right")
    folder = job_folder(settings.data_dir, job.id)
    (folder / "10-crop").mkdir(parents=True)
    (folder / "10-crop" / "chip.txt").write_text("chip")
    (folder / "link.txt").symlink_to(outside / "secret.txt")
    (folder / "linkdir").symlink_to(outside)
    (folder / "log.txt").symlink_to(outside / "secret.txt")
    return folder


TRAVERSALS = [
    "../../../outside/secret.txt",
    "%2e%2e/%2e%2e/%2e%2e/outside/secret.txt",
    "%2e%2e%2f%2e%2e%2f%2e%2e%2foutside%2fsecret.txt",
    "..%2f..%2f..%2foutside%2fsecret.txt",
    "%252e%252e%252f%252e%252e%252f%252e%252e%252foutside%252fsecret.txt",
    "{outside}/secret.txt",
    "%2F{outside_encoded}%2Fsecret.txt",
    "link.txt",
    "linkdir/secret.txt",
    "10-crop/..%2f..%2f..%2f..%2foutside/secret.txt",
    "chip.txt%00.tif",
    "a" * (MAX_COMPONENT_BYTES + 1),
    "a/" * (MAX_PATH_BYTES // 2 + 1),
]


def _urls(base: str, outside: Path) -> list[str]:
    encoded = str(outside).replace("/", "%2F")
    return [f"{base}/{t.format(outside=outside, outside_encoded=encoded)}" for t in TRAVERSALS]


def test_artifact_traversal_is_refused_through_uvicorn(
    job_dir: Path, settings: Settings, outside: Path
):
    with TestClient(create_app(settings)) as in_process, live_server(in_process.app) as url:
        base = f"/api/jobs/{job_dir.name}/artifacts"
        with httpx.Client(base_url=url) as client:
            assert client.get(f"{base}/10-crop/chip.txt").text == "chip"
            for request_path in _urls(base, outside):
                for answer in (client.get(request_path), in_process.get(request_path)):
                    assert 400 <= answer.status_code < 500, (request_path, answer.status_code)
                    assert SECRET not in answer.text, request_path
            log = client.get(f"/api/jobs/{job_dir.name}/log")
            assert log.status_code == 404 and SECRET not in log.text
            listed = {a["path"] for a in client.get(base).json()}
            assert listed == {"10-crop/chip.txt"}


def test_ingest_paths_outside_the_roots_are_refused(
    client: TestClient, archive: Path, outside: Path
):
    (archive / "elsewhere").symlink_to(outside)
    for given in (
        f"{archive}/../outside",
        str(outside / "secret.txt"),
        f"{archive}/elsewhere",
        f"{archive}/x\0y",
        f"{archive}/{'a' * 300}",
        "/" + "a/" * 2100,
        "../outside",
    ):
        answer = client.post("/api/ingest", json={"paths": [given]})
        assert answer.status_code == 400, (given, answer.text)
        assert SECRET not in answer.text
    assert client.get("/api/products").json()["total"] == 0


def test_a_reference_dtm_named_by_path_must_lie_inside_the_roots(
    job_settings: Settings, catalog: Session, tmp_path: Path
):
    """A DTM catalogued from a folder that is no archive root of ``job_settings``: named by
    path it is refused, and by id too (the job would read it outside the roots); once its
    folder is a root, both are accepted."""
    tiny_dtm = catalog.scalars(select(ReferenceDtm)).first()
    elsewhere = tmp_path / "dtms"
    elsewhere.mkdir()
    shutil.copy(tiny_dtm.path, elsewhere / "nac_elsewhere.tif")
    assert not ingest_paths(catalog, [elsewhere], [elsewhere]).errors
    dtm = catalog.scalars(
        select(ReferenceDtm).where(
            ReferenceDtm.path == str((elsewhere / "nac_elsewhere.tif").resolve())
        )
    ).one()
    left, right = product_ids(catalog)[:2]
    request = {"left": left, "right": right, "left_window": WINDOW}
    with TestClient(create_app(job_settings)) as api:
        for given in (dtm.path, f"{tmp_path}/x\0y.tif", "a" * 5000):
            answer = api.post("/api/jobs", json={**request, "reference_dtm": given})
            assert answer.status_code == 422, answer.text
            assert answer.json()["detail"][0]["loc"] == ["body", "reference_dtm"]
        assert (
            "outside the archive roots"
            in api.post("/api/jobs", json={**request, "reference_dtm": dtm.path}).text
        )
        by_id = api.post("/api/jobs", json={**request, "reference_dtm": dtm.id})
        assert by_id.status_code == 422 and "outside the archive roots" in by_id.text
        assert by_id.json()["detail"][0]["loc"] == ["body", "reference_dtm"]
        assert (
            api.post("/api/jobs", json={**request, "reference_dtm": tiny_dtm.id}).status_code == 201
        )
    roots = replace(job_settings, archive_roots=(*job_settings.archive_roots, elsewhere))
    with TestClient(create_app(roots)) as api:
        for given in (dtm.path, dtm.id):
            assert (
                api.post("/api/jobs", json={**request, "reference_dtm": given}).status_code == 201
            )


def test_tiles_of_a_product_outside_the_roots_or_a_traversing_id_are_refused(
    job_settings: Settings, catalog: Session, outside: Path
):
    product = product_ids(catalog)[0]
    with TestClient(create_app(replace(job_settings, archive_roots=()))) as api:
        assert api.get(f"/api/products/{product}/tiles").status_code == 409
        for given in ("..%2f..%2foutside%2fsecret", "%2e%2e%2fcatalog.sqlite"):
            answer = api.get(f"/api/products/{given}/tiles/0/0/0.png")
            assert answer.status_code == 404 and SECRET not in answer.text


def _secret_image(outside: Path, size: int) -> Path:
    """A file outside the roots of ``size`` bytes that spell the secret over and over."""
    path = outside / "secret.img"
    path.write_bytes((SECRET.encode() * (size // len(SECRET) + 1))[:size])
    return path


def test_tiles_read_only_the_image_beside_its_label(
    client: TestClient, settings: Settings, archive: Path, outside: Path, make_product
):
    """The IMG beside a label is a link to a file outside: the product is refused at ingest
    and nothing is built from it; a link to a file in the label's own folder tree is
    followed."""
    label, kept = make_product(archive, 64, 48), make_product(archive / "kept", 64, 48)
    image = label.with_suffix(".img")
    secret = _secret_image(outside, image.stat().st_size)
    image.unlink()
    image.symlink_to(secret)
    moved = kept.parent / "store" / "moved.img"
    moved.parent.mkdir()
    kept.with_suffix(".img").rename(moved)
    kept.with_suffix(".img").symlink_to(moved)
    report = client.post("/api/ingest", json={"paths": [str(archive)]}).json()
    refused = [line for line in report["lines"] if line["status"] == "error"]
    assert [(line["kind"], line["path"]) for line in refused] == [
        ("image", str(image)),
        ("label", str(label)),
    ], report
    assert "leads outside the archive roots" in refused[0]["message"]
    assert SECRET not in str(report)
    for url in (f"/api/products/{label.stem}/tiles", f"/api/products/{label.stem}/tiles/0/0/0.png"):
        answer = client.get(url)
        assert answer.status_code == 404, (url, answer.text)
        assert SECRET not in answer.text
    assert not list(browse_folder(settings.data_dir).glob(f"{label.stem}.*"))
    assert client.get(f"/api/products/{kept.stem}/tiles/0/0/0.png").status_code == 200


def test_a_label_naming_its_image_by_a_path_is_refused_at_ingest(
    client: TestClient, archive: Path, outside: Path, make_product
):
    label = make_product(archive, 64, 48)
    image = label.with_suffix(".img")
    _secret_image(outside, image.stat().st_size)
    label.write_text(label.read_text().replace(f">{image.name}<", ">../outside/secret.img<"))
    lines = client.post("/api/ingest", json={"paths": [str(archive)]}).json()["lines"]
    assert [line["status"] for line in lines if line["kind"] == "label"] == ["error"]
    assert "is not a bare file name" in lines[0]["message"]
    assert client.get(f"/api/products/{label.stem}/tiles/0/0/0.png").status_code == 404


@pytest.mark.parametrize("suffix", [".tif", ".json"])
def test_browse_pyramid_files_that_link_outside_are_refused(
    client: TestClient, settings: Settings, archive: Path, outside: Path, make_product, suffix: str
):
    label = make_product(archive, 64, 48)
    assert client.post("/api/ingest", json={"paths": [str(archive)]}).status_code == 200
    planted = browse_folder(settings.data_dir) / f"{label.stem}{suffix}"
    planted.unlink()
    planted.symlink_to(outside / "secret.txt")
    answer = client.get(f"/api/products/{label.stem}/tiles/0/0/0.png")
    assert answer.status_code == 409 and "link leading out" in answer.json()["detail"]
    assert SECRET not in answer.text
    assert planted.is_symlink() and (outside / "secret.txt").read_text() == SECRET


def test_check_path_text_refuses_nul_and_overlong_text():
    check_path_text("a" * MAX_COMPONENT_BYTES + "/" + "b" * MAX_COMPONENT_BYTES)
    for text, message in (
        ("a\0b", "NUL"),
        ("a" * (MAX_COMPONENT_BYTES + 1), "name longer"),
        ("é" * 128, "name longer"),  # 256 bytes in UTF-8
        ("ab/" * 1366, "longer than 4096"),
    ):
        with pytest.raises(PathRefused, match=message):
            check_path_text(text)


def test_resolve_relative_stays_inside_its_folder(tmp_path: Path, outside: Path):
    base = tmp_path / "jobs" / "one"
    (base / "sub").mkdir(parents=True)
    (base / "sub" / "file.txt").write_text("x")
    (base / "inner").symlink_to(base / "sub")
    (base / "out").symlink_to(outside / "secret.txt")
    assert resolve_relative("sub/file.txt", base, (tmp_path,)) == base / "sub" / "file.txt"
    assert resolve_relative("inner/file.txt", base, (tmp_path,)) == base / "sub" / "file.txt"
    for given, message in (
        ("../one/sub/file.txt", "'..'"),
        ("/etc/passwd", "relative"),
        ("sub\\file.txt", "relative"),
        ("C:file.txt", "relative"),
        ("out", "leads outside"),
        ("sub/absent", "no such file"),
        ("sub", "no such file"),
    ):
        with pytest.raises(PathRefused, match=message):
            resolve_relative(given, base, (tmp_path,))
    with pytest.raises(PathRefused, match="leads outside"):  # inside base, outside the roots
        resolve_relative("sub/file.txt", base, (outside,))


def test_resolve_inside_follows_links_and_checks_the_roots(tmp_path: Path, outside: Path):
    root = tmp_path / "root"
    root.mkdir()
    (root / "away").symlink_to(outside)
    assert resolve_inside(root, (root,)) == root.resolve()
    messages = []
    for given in (
        root / "away",
        f"{root}/../outside",
        root / "absent",
        outside / "absent",
        outside / "secret.txt",
        "~nobody-at-all/x",
        root / "loop",
    ):
        if given == root / "loop":
            (root / "loop").symlink_to(root / "loop")
        with pytest.raises(PathRefused) as refused:
            resolve_inside(given, (root,))
        messages.append(str(refused.value).replace(str(given), "<path>"))
    assert len(set(messages)) == 1, messages  # missing or outside: the same answer
    assert "no such file or folder, or it is outside the archive roots" in messages[0]


# --- one rule for every file the server or a job opens (server.core.file_access) ------------


def test_ingest_answers_the_same_for_missing_and_outside_paths(
    client: TestClient, archive: Path, outside: Path
):
    """No existence oracle: a path outside the roots that exists, one that does not, and
    a missing one inside the roots get the same answer (but for the path itself)."""
    answers = []
    for given in (
        "/etc/doesnotexist",
        "/etc/passwd",
        str(outside / "secret.txt"),
        str(outside / "absent.txt"),
        str(archive / "absent"),
        "~nobody/x",
    ):
        answer = client.post("/api/ingest", json={"paths": [given]})
        assert answer.status_code == 400, (given, answer.text)
        answers.append(answer.json()["detail"].replace(given, "<path>"))
    assert len(set(answers)) == 1, answers


@pytest.fixture
def tiny_copy(archive: Path, tiny_archive: Path) -> Path:
    """A copy of the tiny archive (labels, images, ISDs, NAC DTM) inside the archive root."""
    return Path(shutil.copytree(tiny_archive / "tiny", archive / "tiny"))


def _labels(folder: Path) -> list[Path]:
    return sorted(folder.glob("*.xml"))


def _swap_for_a_link(target: Path, outside: Path, content: bytes | None = None) -> Path:
    """Replace ``target`` by a link to a file outside the roots holding ``content`` (by
    default a copy of the target: a valid image or ISD, just outside)."""
    planted = outside / f"planted{target.suffix}"
    planted.write_bytes(target.read_bytes() if content is None else content)
    target.unlink()
    target.symlink_to(planted)
    return planted


def _secret_bytes(size: int) -> bytes:
    return (SECRET.encode() * (size // len(SECRET) + 1))[:size]


@pytest.mark.parametrize("kind", ["image", "camera"])
def test_a_product_whose_image_or_isd_links_outside_is_refused_at_ingest(
    client: TestClient, tiny_copy: Path, outside: Path, kind: str
):
    """An IMG (a file of the right size holding a secret) or an ISD (like /etc/passwd)
    beside a label is a link to a file outside: nothing of it is read or hashed, the
    product is not catalogued and the report says which file leads outside."""
    label = _labels(tiny_copy)[0]
    target = label.with_suffix(".img" if kind == "image" else ".json")
    _swap_for_a_link(target, outside, _secret_bytes(target.stat().st_size))
    report = client.post("/api/ingest", json={"paths": [str(tiny_copy)]}).json()
    errors = [(line["kind"], line["path"]) for line in report["lines"] if line["status"] == "error"]
    assert errors == [(kind, str(target)), ("label", str(label))], report
    message = next(line["message"] for line in report["lines"] if line["path"] == str(target))
    assert "leads outside the archive roots" in message
    assert client.get(f"/api/products/{label.stem}").status_code == 404
    assert report["counts"]["added"] >= 2  # the other products are catalogued
    secret_hash = hashlib.sha256(_secret_bytes(target.stat().st_size)).hexdigest()
    assert secret_hash not in str(report) and SECRET not in str(report)
    for product in client.get("/api/products").json()["items"]:
        assert product["camera"]["sha256"] != secret_hash


def _pair_of(client: TestClient, label: Path) -> int:
    pairs = client.get("/api/pairs", params={"status": "all"}).json()["items"]
    return next(pair["id"] for pair in pairs if pair["left_id"] == label.stem)


@pytest.mark.parametrize("kind", ["image", "camera"])
def test_a_link_swapped_in_after_ingest_is_refused_at_open(
    client: TestClient, tiny_copy: Path, outside: Path, kind: str
):
    """Catalogued while its files were inside; then the IMG or the ISD becomes a link to a
    file outside (a readable one, just elsewhere): the geometry endpoints and job
    submission refuse the product, saying why, and read nothing of it."""
    assert (
        not client.post("/api/ingest", json={"paths": [str(tiny_copy)]})
        .json()["counts"]
        .get("error")
    )
    label = next(path for path in _labels(tiny_copy) if _has_pair(client, path))
    pair = _pair_of(client, label)
    before = client.post(f"/api/pairs/{pair}/propose-window", json={"left_window": WINDOW})
    assert before.status_code == 200, before.text
    target = label.with_suffix(".img" if kind == "image" else ".json")
    _swap_for_a_link(target, outside)
    for path in (f"/api/pairs/{pair}/propose-window", f"/api/pairs/{pair}/overlap"):
        answer = (
            client.post(path, json={"left_window": WINDOW})
            if "propose" in path
            else client.get(path)
        )
        assert answer.status_code == 409, (path, answer.text)
        assert "leads outside the archive roots" in answer.json()["detail"]
        assert str(target) in answer.json()["detail"]
    job = client.post("/api/jobs", json={"pair_id": pair, "left_window": WINDOW})
    assert job.status_code == 422, job.text
    [error] = job.json()["detail"]
    assert error["loc"] == ["body", "left"] and "leads outside" in error["msg"]
    assert client.get("/api/jobs").json()["total"] == 0


def _has_pair(client: TestClient, label: Path) -> bool:
    pairs = client.get("/api/pairs", params={"status": "all"}).json()["items"]
    return any(pair["left_id"] == label.stem for pair in pairs)


@pytest.mark.parametrize("kind", ["image", "camera"])
def test_a_job_queued_before_the_swap_fails_before_its_crop_reads_anything(
    settings: Settings, tiny_copy: Path, outside: Path, kind: str
):
    """A crop job queued while the files were inside; the IMG (now a secret of the same
    size) or the ISD becomes a link outside before a worker starts it: the job fails,
    naming the file, and its crop stage never ran (no 10-crop/left.tif to download)."""
    quick = replace(settings, jobs=JobSettings.from_env(QUICK_ENV))
    with TestClient(create_app(quick)) as api:
        assert api.post("/api/ingest", json={"paths": [str(tiny_copy)]}).status_code == 200
        label = next(path for path in _labels(tiny_copy) if _has_pair(api, path))
        answer = api.post(
            "/api/jobs",
            json={"pair_id": _pair_of(api, label), "left_window": WINDOW, "stages": "crop"},
        )
        assert answer.status_code == 201, answer.text
        job_id = answer.json()["id"]
        target = label.with_suffix(".img" if kind == "image" else ".json")
        _swap_for_a_link(
            target, outside, _secret_bytes(target.stat().st_size) if kind == "image" else None
        )
        with embedded_worker(quick):
            job = api_state(api, job_id, ("succeeded", "failed"), timeout=120)
        assert job["state"] == "failed", job
        assert "input refused" in job["error_message"]
        assert str(target) in job["error_message"]
        crop = api.get(f"/api/jobs/{job_id}/artifacts/10-crop/left.tif")
        assert crop.status_code == 404 and SECRET.encode() not in crop.content
        assert not (job_folder(quick.data_dir, job_id) / "10-crop").exists()
