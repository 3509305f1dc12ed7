"""The Dask plumbing: a local cluster sized from the machine or the settings, or the
scheduler of ``OHRC_DASK_SCHEDULER``; tiles mapped over it give the serial result; the job
detail shows the dashboard."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from distributed import LocalCluster
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from jobs_pipeline import TEST_PIPELINE, TEST_STAGES
from jobs_support import WINDOW, api_state, product_ids
from pipeline.stage import run_stages
from pipeline.worker_start import TILE_WORK_MODULES
from server.api.app import create_app
from server.core.settings import JobSettings, Settings, SettingsError
from server.jobs.dask_client import close_client, dashboard_link, get_client
from server.jobs.files import job_folder

SMOOTH = "20-smooth/smooth.npy"


def _spec(archive: Path) -> dict:
    left, right = sorted(archive.glob("*/*.xml"))[:2]
    return {"left": str(left), "right": str(right), "left_window": WINDOW, "band_rows": 16}


def test_tiles_over_a_local_cluster_equal_the_serial_result(tiny_archive: Path, tmp_path: Path):
    client = get_client(JobSettings(dask_workers=2))
    try:
        assert len(client.scheduler_info()["workers"]) == 2
        assert dashboard_link(client).startswith("http://")
        bound = [
            sock.getsockname()[0] for sock in client.cluster.scheduler.http_server._sockets.values()
        ]
        assert bound and set(bound) == {"127.0.0.1"}  # the dashboard: loopback only
        niceness = client.run(os.getpriority, os.PRIO_PROCESS, 0)  # the worker's event loop
        assert set(niceness.values()) == {JobSettings.job_nice}
        trim = client.run(os.environ.get, "MALLOC_TRIM_THRESHOLD_")  # glibc's own thresholds
        assert set(trim.values()) == {None}
        missing = client.run(lambda: sorted(set(TILE_WORK_MODULES) - set(sys.modules)))
        assert set(map(tuple, missing.values())) == {()}  # imported when the worker started
        over_dask = run_stages(
            list(TEST_STAGES), _spec(tiny_archive), tmp_path / "dask", client=client
        )
    finally:
        close_client(client)
    serial = run_stages(list(TEST_STAGES), _spec(tiny_archive), tmp_path / "serial")
    assert over_dask["smooth"]["figures"] == {"bands": 20, "dask": True}
    assert serial["smooth"]["figures"] == {"bands": 20, "dask": False}
    assert (tmp_path / "dask" / SMOOTH).read_bytes() == (tmp_path / "serial" / SMOOTH).read_bytes()
    assert over_dask["total"]["figures"] == serial["total"]["figures"]


def test_a_job_maps_its_tiles_over_the_configured_scheduler(
    job_settings: Settings, catalog: Session, tiny_archive: Path, tmp_path: Path
):
    with LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        protocol="tcp://",
        dashboard_address=":0",
    ) as cluster:
        settings = Settings.from_env(
            {
                "DATABASE_URL": job_settings.database_url,
                "OHRC_DASK_SCHEDULER": cluster.scheduler_address,
                "OHRC_ARCHIVE_ROOTS": str(tiny_archive),
            },
            data_dir=job_settings.data_dir,
        )
        app = create_app(settings, worker=True)
        app.state.job_pipeline = TEST_PIPELINE
        left, right = product_ids(catalog)[:2]
        with TestClient(app) as api:
            job_id = api.post(
                "/api/jobs",
                json={
                    "left": left,
                    "right": right,
                    "left_window": WINDOW,
                    "parameters": {"band_rows": 16},
                },
            ).json()["id"]
            job = api_state(api, job_id, ("succeeded", "failed"), 60)
        assert job["state"] == "succeeded", job["error_message"]
        assert job["dask_dashboard"] == cluster.dashboard_link
    assert job["stages"][1]["figures"] == {"bands": 20, "dask": True}
    serial = tmp_path / "serial"
    run_stages(list(TEST_STAGES), job["spec"], serial)
    job_dir = job_folder(settings.data_dir, job_id)
    assert (job_dir / SMOOTH).read_bytes() == (serial / SMOOTH).read_bytes()


def test_dask_settings_from_the_environment():
    assert get_client(JobSettings.from_env({"OHRC_DASK_WORKERS": "0"})) is None
    cores = len(os.sched_getaffinity(0))
    assert JobSettings.from_env({}).local_dask_workers == cores
    assert JobSettings.from_env({"OHRC_DASK_WORKERS": "3"}).local_dask_workers == 3
    scheduler = JobSettings.from_env({"OHRC_DASK_SCHEDULER": "tcp://sched:8786"})
    assert scheduler.dask_scheduler == "tcp://sched:8786"
    assert JobSettings.from_env({"OHRC_JOB_NICE": "0"}).job_nice == 0
    assert JobSettings.from_env({}).dask_dashboard == "127.0.0.1:8787"
    assert (
        JobSettings.from_env({"OHRC_DASK_DASHBOARD": "0.0.0.0:9787"}).dask_dashboard
        == "0.0.0.0:9787"
    )
    for env, message in (
        ({"OHRC_DASK_WORKERS": "-1"}, "OHRC_DASK_WORKERS must be a non-negative whole number"),
        ({"OHRC_JOB_STALE_S": "1"}, "more than twice OHRC_JOB_HEARTBEAT_S"),
        ({"OHRC_WORKER_CONCURRENCY": "0"}, "must be a positive"),
        ({"OHRC_JOB_NICE": "20"}, "OHRC_JOB_NICE must be 0 to 19"),
        ({"OHRC_DASK_DASHBOARD": "8787"}, "OHRC_DASK_DASHBOARD must be"),
    ):
        with pytest.raises(SettingsError, match=message):
            JobSettings.from_env(env)
