"""Data safety: an ingest killed mid-run leaves a consistent catalog that a re-ingest
completes; SQLite writers wait for each other; a job needing more disk than is free is
refused with both figures, at submission and again when a worker or ``ohrc run`` starts it;
``DELETE /api/jobs/{id}`` and ``ohrc prune`` remove a job's
folder and row together and never a running job."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from datetime import timedelta
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text, update
from sqlalchemy.orm import Session

from jobs_pipeline import TEST_PIPELINE
from jobs_support import REPO_ROOT, WINDOW, api_state, job_row, product_ids, submit_jobs, wait_for
from server.api.app import create_app
from server.catalog.ingest import ingest_paths
from server.cli import main
from server.core.db import make_engine
from server.core.models import Job, utc_now
from server.core.settings import Settings
from server.jobs import queue
from server.jobs.files import estimated_job_bytes, job_folder
from server.jobs.worker import embedded_worker
from tests.server.conftest import row_counts

PRODUCTS = 40


@pytest.fixture
def many_products(tmp_path: Path, make_product, fixtures_dir: Path) -> Path:
    """An archive of PRODUCTS small products (apart from each other, so few pairs), each
    with a camera file beside its label (the real ISD, which belongs to another image:
    the camera is catalogued as invalid, which is enough to check its row)."""
    folder = tmp_path / "many"
    isd = fixtures_dir / "ch2_ohr_nrp_20251109T1108358871_d_img_d18_isd.json"
    for index in range(PRODUCTS):
        lat, lon = -80.0 + index, (index * 7.0) % 360.0
        corners = [(lat + 0.01, lon), (lat + 0.01, lon + 0.02), (lat, lon + 0.02), (lat, lon)]
        label = make_product(folder, 8, 12, corners=corners)
        shutil.copy(isd, label.with_suffix(".json"))
    return folder


def _consistency(database: Path, archive: Path) -> int:
    """Check the catalog after a crash; return the number of products it holds."""
    with sqlite3.connect(database) as db:
        assert db.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        assert db.execute("PRAGMA foreign_key_check").fetchall() == []
        products = db.execute("SELECT id, label_path, image_status FROM products").fetchall()
        cameras = dict(db.execute("SELECT product_id, isd_path FROM cameras").fetchall())
        events = {
            row[0]
            for row in db.execute(
                "SELECT DISTINCT product_id FROM ingestion_events WHERE kind = 'label'"
            )
        }
    for product_id, label_path, image_status in products:
        label = Path(label_path)
        assert label.parent == archive and image_status == "ok"
        assert cameras[product_id] == str(label.with_suffix(".json"))  # its camera row too
        assert product_id in events  # and its report lines, in the same transaction
    assert set(cameras) == {row[0] for row in products}
    return len(products)


def test_an_ingest_killed_mid_run_leaves_a_consistent_catalog(
    many_products: Path, settings: Settings, session: Session
):
    env = {
        **os.environ,
        "OHRC_DATA_DIR": str(settings.data_dir),
        "DATABASE_URL": settings.database_url,
    }
    process = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "ingest", str(many_products)],
        cwd=REPO_ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    database = settings.data_dir / "catalog.sqlite"
    try:

        def some_products() -> bool:
            with sqlite3.connect(database, timeout=10) as db:
                return db.execute("SELECT count(*) FROM products").fetchone()[0] >= 8

        wait_for(some_products, 60, "the ingest to catalogue some products")
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    catalogued = _consistency(database, many_products)
    assert 8 <= catalogued < PRODUCTS, "the ingest finished before it was killed"

    report = ingest_paths(session, [many_products], [many_products])
    assert all(line.kind == "camera" for line in report.errors)  # the invalid cameras
    statuses = [line.status for line in report.lines if line.kind == "label"]
    assert statuses.count("unchanged") == catalogued
    assert statuses.count("added") == PRODUCTS - catalogued
    assert _consistency(database, many_products) == PRODUCTS


def test_sqlite_writers_wait_for_each_other_instead_of_failing(
    settings: Settings, session: Session
):
    """A writer holding the lock for a second does not make another one fail: the busy
    timeout makes it wait (the API, the workers and an ingest share one file)."""
    engine = make_engine(settings.database_url)
    held, released = threading.Event(), threading.Event()

    def hold_the_write_lock() -> None:
        with engine.connect() as connection:
            connection.exec_driver_sql("BEGIN IMMEDIATE")
            held.set()
            time.sleep(1.0)
            connection.exec_driver_sql("COMMIT")
            released.set()

    holder = threading.Thread(target=hold_the_write_lock)
    holder.start()
    held.wait(10)
    started = time.monotonic()
    job = queue.submit(session, {"left_window": WINDOW}, "left", "right")
    waited = time.monotonic() - started
    holder.join()
    engine.dispose()
    assert released.is_set() and waited > 0.5 and session.get(Job, job.id) is not None


# Free disk ------------------------------------------------------------------------------


@pytest.fixture
def idle_api(job_settings: Settings, catalog: Session) -> Iterator[TestClient]:
    """The application without a worker, on the catalogued tiny archive."""
    app = create_app(job_settings)
    app.state.job_pipeline = TEST_PIPELINE
    with TestClient(app) as client:
        yield client


def _request(session: Session) -> dict:
    left, right = product_ids(session)[:2]
    return {"left": left, "right": right, "left_window": WINDOW}


def test_a_job_needing_more_disk_than_is_free_is_refused_with_both_figures(
    job_settings: Settings, catalog: Session
):
    free = shutil.disk_usage(job_settings.data_dir).free
    need = estimated_job_bytes({"left_window": WINDOW})
    assert need == 1_000_000 + 64 * 256 * 320
    short = replace(job_settings, min_free_bytes=free)  # a reserve leaving too little room
    app = create_app(short)
    app.state.job_pipeline = TEST_PIPELINE
    with TestClient(app) as api:
        answer = api.post("/api/jobs", json=_request(catalog))
        assert answer.status_code == 507, answer.text
        message = answer.json()["detail"]
        said_free = int(
            re.search(r"([\d,]+) bytes \([\d.]+ GB\) free", message)[1].replace(",", "")
        )
        assert abs(said_free - free) < 0.01 * free  # the figure measured at submission
        assert f"needs about {need:,} bytes" in message and "OHRC_MIN_FREE_BYTES" in message
        assert api.get("/api/jobs").json()["total"] == 0
    with TestClient(create_app(job_settings)) as api:  # the default reserve: accepted
        assert api.post("/api/jobs", json=_request(catalog)).status_code == 201


FREE_FIGURE = re.compile(r"([\d,]+) bytes \([\d.]+ GB\) free")


def _said_free(message: str) -> int:
    """The free disk (bytes) a disk message states."""
    return int(FREE_FIGURE.search(message)[1].replace(",", ""))


def test_a_worker_fails_a_job_whose_disk_ran_short_before_its_first_stage(
    job_settings: Settings, catalog: Session
):
    """Queued while the disk sufficed; by the time a worker claims it, the reserve leaves
    too little room (the real free space of the data directory's file system)."""
    job_id = submit_jobs(catalog, 1)[0]
    free = shutil.disk_usage(job_settings.data_dir).free
    short = replace(job_settings, min_free_bytes=free)
    with embedded_worker(short, TEST_PIPELINE):
        row = wait_for(
            lambda: (job := job_row(short, job_id)).state == "failed" and job, 60, "the job to fail"
        )
    message = row.error_message
    assert message.startswith(
        f"not enough free disk for the job in {job_folder(short.data_dir, job_id)}"
    )
    assert abs(_said_free(message) - free) < 0.01 * free
    assert f"needs about {estimated_job_bytes({'left_window': WINDOW}):,} bytes" in message
    assert "OHRC_DATA_DIR" in message and row.error_stage is None
    folder = job_folder(short.data_dir, job_id)
    assert sorted(path.name for path in folder.iterdir()) == ["log.txt"]  # no stage ran
    log = (folder / "log.txt").read_text()
    assert f"ERROR job failed: {message}" in log


def test_ohrc_run_refuses_a_job_folder_short_of_disk_and_runs_one_with_room(
    tiny_archive: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture,
):
    left, right = map(str, sorted(tiny_archive.rglob("*.xml"))[:2])  # the first pair
    out = tmp_path / "runs" / "first"
    command = [
        "run",
        left,
        right,
        "--left-window",
        *map(str, WINDOW),
        "--out",
        str(out),
        "--stages",
        "crop",
    ]
    free = shutil.disk_usage(tmp_path).free
    monkeypatch.setenv("OHRC_MIN_FREE_BYTES", str(free))
    assert main(command) == 2
    message = capsys.readouterr().err.strip()
    assert message.startswith(f"ohrc run: not enough free disk for the job in {out}")
    assert abs(_said_free(message) - free) < 0.01 * free
    assert "give --out a folder on a larger disk" in message
    assert sorted(path.name for path in out.iterdir()) == ["log.txt"]
    assert message.removeprefix("ohrc run: ") in (out / "log.txt").read_text()
    monkeypatch.delenv("OHRC_MIN_FREE_BYTES")  # the default reserve: room enough
    assert main(command) == 0
    assert json.loads((out / "10-crop" / "done.json").read_text())["stage"] == "crop"


# Deleting and pruning jobs --------------------------------------------------------------


def test_delete_removes_the_folder_and_the_row_and_refuses_a_running_job(
    job_settings: Settings, catalog: Session
):
    app = create_app(job_settings, worker=True)
    app.state.job_pipeline = TEST_PIPELINE
    with TestClient(app) as api:
        slow = {**_request(catalog), "parameters": {"delay_s": 0.2, "band_rows": 16}}
        job_id = api.post("/api/jobs", json=slow).json()["id"]
        api_state(api, job_id, ("running",))
        folder = job_folder(job_settings.data_dir, job_id)
        wait_for(folder.is_dir, 20, "the job folder")
        refused = api.delete(f"/api/jobs/{job_id}")
        assert refused.status_code == 409 and "cancel it first" in refused.json()["detail"]
        assert folder.is_dir()
        api.post(f"/api/jobs/{job_id}/cancel")
        api_state(api, job_id, ("cancelled",))
        assert api.delete(f"/api/jobs/{job_id}").status_code == 204
        assert not folder.exists() and not list(folder.parent.iterdir())
        assert api.get(f"/api/jobs/{job_id}").status_code == 404
        assert api.delete(f"/api/jobs/{job_id}").status_code == 404
        assert api.delete("/api/jobs/not-a-job").status_code == 404
    catalog.expire_all()
    assert row_counts(catalog)["jobs"] == 0


def test_a_queued_job_is_deleted_at_once(idle_api: TestClient, catalog: Session):
    job_id = idle_api.post("/api/jobs", json=_request(catalog)).json()["id"]
    assert idle_api.delete(f"/api/jobs/{job_id}").status_code == 204
    assert idle_api.get("/api/jobs").json()["total"] == 0


def _aged_job(session: Session, data_dir: Path, state: str, days: float) -> str:
    """A job in ``state`` that finished ``days`` ago, with a folder of 1000 bytes."""
    job = queue.submit(session, {"left_window": WINDOW}, "left", "right")
    session.execute(
        update(Job)
        .where(Job.id == job.id)
        .values(state=state, finished_at=utc_now() - timedelta(days=days))
    )
    session.commit()
    folder = job_folder(data_dir, job.id)
    folder.mkdir(parents=True)
    (folder / "log.txt").write_bytes(b"x" * 1000)
    return job.id


def test_prune_removes_old_finished_jobs_with_their_folders(
    settings: Settings,
    session: Session,
    capsys: pytest.CaptureFixture,
    monkeypatch: pytest.MonkeyPatch,
):
    monkeypatch.delenv("DATABASE_URL", raising=False)
    data = settings.data_dir
    old_ok, old_failed = (_aged_job(session, data, s, 10) for s in ("succeeded", "failed"))
    recent = _aged_job(session, data, "succeeded", 2)
    running = _aged_job(session, data, "running", 30)
    prune = ["prune", "--older-than", "7", "--data-dir", str(data), "--json"]

    assert main([*prune, "--dry-run"]) == 0
    planned = json.loads(capsys.readouterr().out)
    assert [job["id"] for job in planned["jobs"]] == [old_ok, old_failed]
    assert planned["bytes"] == 2000 and job_folder(data, old_ok).is_dir()

    assert main([*prune, "--state", "failed"]) == 0
    assert [job["id"] for job in json.loads(capsys.readouterr().out)["jobs"]] == [old_failed]
    assert main(prune[:-1]) == 0
    assert "deleted 1 jobs finished more than 7 days ago" in capsys.readouterr().out
    session.expire_all()
    remaining = {row[0] for row in session.execute(text("SELECT id FROM jobs"))}
    assert remaining == {recent, running}
    assert {p.name for p in (data / "jobs").iterdir()} == {recent, running}


def test_ohrc_run_whole_overlap_over_dask_workers(tiny_archive: Path, tmp_path: Path, capsys):
    """``ohrc run --whole-overlap``: the left window of the pair's common footprint, the
    tiles on a local cluster of two worker processes."""
    from pipeline.formats.product import Product
    from pipeline.stages.crop import whole_overlap_window

    left, right = map(str, sorted(tiny_archive.rglob("*.xml"))[:2])  # the first pair
    out = tmp_path / "whole"
    command = ["run", left, right, "--whole-overlap", "--workers", "2", "--tile-px", "128"]
    assert main([*command, "--stages", "crop..stereo", "--out", str(out)]) == 0
    window = whole_overlap_window(Product.open(left), Product.open(right)).as_list()
    assert f"whole overlap: left window {window}" in capsys.readouterr().err
    crop = json.loads((out / "10-crop" / "done.json").read_text())["figures"]
    assert crop["left_window"] == window
    stereo = json.loads((out / "40-stereo" / "done.json").read_text())["figures"]
    assert stereo["tiles"] > 1 and stereo["valid_fraction"] > 0.5
