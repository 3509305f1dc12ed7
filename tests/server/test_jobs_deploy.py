"""The container deployment, checked without a container engine: every service of
docker-compose.yml runs a real ``ohrc`` or ``dask`` command with options those commands
accept, and the services agree on the data volume, the database and the scheduler; the
Dockerfile builds the image they share; ``make test`` (which CI runs) starts PostgreSQL."""

from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import urlsplit

import pytest
import yaml
from distributed.cli.dask_scheduler import main as dask_scheduler
from distributed.cli.dask_worker import main as dask_worker
from sqlalchemy import make_url

from server.cli import build_parser
from server.core.settings import Settings

REPO = Path(__file__).resolve().parents[2]
OHRC_SERVICES = ("api", "worker", "dask-scheduler", "dask-worker")


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((REPO / "docker-compose.yml").read_text())


def _ohrc(command: list[str]):
    assert command[0] == "ohrc", command
    return build_parser().parse_args(command[1:])  # exits (fails the test) on a bad option


def _dask(command: list[str]) -> dict:
    assert command[:2] in (["dask", "scheduler"], ["dask", "worker"]), command
    cli = dask_scheduler if command[1] == "scheduler" else dask_worker
    return cli.make_context(f"dask {command[1]}", list(command[2:])).params


def test_the_services_and_their_commands(compose: dict):
    services = compose["services"]
    assert set(services) == {"postgres", *OHRC_SERVICES}
    api = _ohrc(services["api"]["command"])
    assert (api.name, api.host, api.no_worker) == ("serve", "0.0.0.0", True)
    assert f"{api.port}:{api.port}" in services["api"]["ports"]
    worker = _ohrc(services["worker"]["command"])
    assert worker.name == "worker" and worker.concurrency >= 1
    assert services["worker"]["stop_signal"] == "SIGTERM"
    scheduler = _dask(services["dask-scheduler"]["command"])
    dashboard_port = scheduler["dashboard_address"].rsplit(":", 1)[1]
    assert services["dask-scheduler"]["ports"] == [f"127.0.0.1:{dashboard_port}:{dashboard_port}"]
    dask_workers = _dask(services["dask-worker"]["command"])
    assert (
        "deploy" not in services["dask-worker"]
        and "container_name" not in (services["dask-worker"])
    )  # scalable: --scale dask-worker=N
    scheduler_url = services["worker"]["environment"]["OHRC_DASK_SCHEDULER"]
    assert dask_workers["scheduler"] == scheduler_url
    assert urlsplit(scheduler_url).hostname == "dask-scheduler"
    assert urlsplit(scheduler_url).port == int(scheduler["port"])


def test_volumes_environment_and_database_agree(compose: dict):
    services = compose["services"]
    environments = [services[name]["environment"] for name in OHRC_SERVICES]
    assert all(env == environments[0] for env in environments)
    env = environments[0]
    data_dir = env["OHRC_DATA_DIR"]
    for name in OHRC_SERVICES:
        assert f"data:{data_dir}" in services[name]["volumes"], name
        assert services[name]["image"] == services["api"]["image"]
    assert set(compose["volumes"]) == {"data", "postgres"}
    assert _ohrc(services["worker"]["command"]).data_dir == data_dir
    assert Path(env["OHRC_ARCHIVE_ROOTS"]).is_relative_to(data_dir)
    url = make_url(env["DATABASE_URL"])
    database = services["postgres"]["environment"]
    assert (url.host, url.port) == ("postgres", 5432)
    assert (url.username, url.password, url.database) == (
        database["POSTGRES_USER"],
        database["POSTGRES_PASSWORD"],
        database["POSTGRES_DB"],
    )
    url.get_dialect()  # the driver is installed
    settings = Settings.from_env(env)
    assert settings.jobs.dask_scheduler == env["OHRC_DASK_SCHEDULER"]
    assert services["worker"]["depends_on"]["api"]["condition"] == "service_healthy"


def test_the_dockerfile_installs_the_project_for_every_service():
    dockerfile = (REPO / "Dockerfile").read_text()
    python = re.search(r"^FROM python:(\d+\.\d+)", dockerfile, re.M).group(1)
    pyproject = (REPO / "pyproject.toml").read_text()
    assert f'requires-python = ">={python}"' in pyproject
    for folder in ("pipeline", "server", "alembic", "web"):
        assert re.search(rf"^COPY {folder} \./{folder}$", dockerfile, re.M), folder
        assert (REPO / folder).is_dir()
    assert "pip install -e ." in dockerfile  # migrations and web files sit beside the code
    command = re.search(r"^CMD (\[.*\])$", dockerfile, re.M).group(1)
    assert _ohrc(yaml.safe_load(command)).name == "serve"


def test_make_test_runs_the_suite_beside_postgresql():
    makefile = (REPO / "Makefile").read_text()
    recipe = re.search(r"^test:.*\n((?:\t.*\n)+)", makefile, re.M).group(1)
    assert any(
        "sh scripts/postgres-test.sh " in line and "pytest" in line for line in recipe.splitlines()
    )
    assert "make test" in (REPO / ".ci/run").read_text()
    script = (REPO / "scripts/postgres-test.sh").read_text()
    assert "OHRC_TEST_POSTGRES_URL" in script and "listen_addresses=127.0.0.1" in script


def test_the_dask_services_read_the_pipelines_dask_settings(compose: dict):
    from pipeline.dask_settings import DASK_SETTINGS

    workdir = re.search(r"^WORKDIR (\S+)$", (REPO / "Dockerfile").read_text(), re.M).group(1)
    for name in ("dask-scheduler", "dask-worker"):
        path = Path(compose["services"][name]["environment"]["DASK_CONFIG"])
        assert path == Path(workdir) / DASK_SETTINGS.relative_to(REPO), name
    settings = yaml.safe_load(DASK_SETTINGS.read_text())
    assert settings["distributed"]["nanny"]["pre-spawn-environ"] == {"MALLOC_TRIM_THRESHOLD_": None}
    assert settings["distributed"]["worker"]["preload"] == ["pipeline.worker_start"]
