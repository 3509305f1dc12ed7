"""Helpers of the browser tests and the catalog page benchmark: the web scenario's archive,
``ohrc serve`` on a free loopback port, ingestion, Debian's Chromium, screenshots."""
from __future__ import annotations

import contextlib
import io
import os
import socket
import subprocess
import sys
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from pipeline.synthetic.archive import Scenario
from pipeline.synthetic.presets import tiny
from pipeline.synthetic.scenario import ImageSpec, NacSpec, PeriodSpec, SiteSpec
from pipeline.synthetic.terrain import TerrainSpec

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-background-networking"]
REPO_ROOT = Path(__file__).resolve().parents[2]
WEB_DIST = REPO_ROOT / "web" / "dist"
SCREENSHOTS = REPO_ROOT / "test-artifacts" / "screenshots"


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _wait_until_up(url: str, process: subprocess.Popen, timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"server exited with status {process.returncode}")
        try:
            with urllib.request.urlopen(url, timeout=2):
                return
        except OSError:
            time.sleep(0.2)
    raise TimeoutError(f"server at {url} did not answer within {timeout_s} s")


def web_scenario() -> Scenario:
    """The ``tiny`` preset's mid-latitude site (three 256 x 320 images) plus a small polar
    site (69 S 32 E) with a raw and a calibrated image: four candidate pairs, two
    projections and both processing levels in seconds, where the ``demo`` archive takes a
    minute to build."""
    polar = SiteSpec(
        "south", 32.0, -69.0,
        TerrainSpec(size_m=130.0, posting_m=0.125, seed=2, crater_min_diameter_m=3.0),
        (PeriodSpec(sun_elevation_deg=12.0, morning=True, altitude_m=100e3, ascending=False,
                    images=(ImageSpec(0), ImageSpec(1, pitch_deg=8.0, level="calibrated")),
                    pair_b_over_h=(0, 1, 0.6)),),
        lines=320, samples=256, nac=NacSpec(posting_m=2.0))
    return Scenario("web", (tiny().sites[0], polar))


@dataclass(frozen=True)
class LiveServer:
    """A running ``ohrc serve`` over an ingested data directory."""

    base: str
    data_dir: Path


def start_server(data_dir: Path, log_path: Path, *options: str) -> tuple[subprocess.Popen, str]:
    """``ohrc serve`` on a free loopback port over ``data_dir`` with ``options`` (such as
    ``--no-worker``), up and answering."""
    port = _free_port()
    log = log_path.open("w")
    env = {**os.environ, "OHRC_VISER_PORT": str(_free_port())}  # its 3D view, if opened
    process = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "serve", "--data-dir", str(data_dir),
         "--host", "127.0.0.1", "--port", str(port), *options],
        cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT, env=env)
    log.close()
    base = f"http://127.0.0.1:{port}"
    try:
        _wait_until_up(f"{base}/api/health", process)
    except BaseException:
        stop_server(process)
        raise
    return process, base


def stop_server(process: subprocess.Popen) -> None:
    process.terminate()
    try:
        process.wait(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def ingest(data_dir: Path, *paths: Path) -> None:
    """``ohrc ingest`` into ``data_dir`` (products, reference DTMs, the pair table), run in
    this process: the test process has the pipeline imported already."""
    from server.cli import main

    with contextlib.redirect_stdout(io.StringIO()):
        status = main(["ingest", *map(str, paths), "--data-dir", str(data_dir), "--json"])
    if status != 0:
        raise RuntimeError(f"ohrc ingest {' '.join(map(str, paths))} exited with {status}")


def screenshot(page, name: str) -> Path:
    """Save a full-page PNG under test-artifacts/screenshots/."""
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=True)
    return path
