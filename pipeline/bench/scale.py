"""``ohrc bench scale``: tiled jobs on the synthetic strip preset (two 12 000-sample images,
B/H 0.6): peak memory of every process whatever the window, throughput in Mpx per core-hour,
the speed-up from one Dask worker process to two with the DEM's bits unchanged, and the
DEM's accuracy at the tiles' seams against away from them.

A job runs in this process (as the job process of a worker does) with its tiles on a local
cluster of single-threaded worker processes; a sampler reads the resident memory of this
process and of every child every ``SAMPLE_S`` while the job runs. Windows are <width,
height> px at the start of the left image's overlap with the right one (``ohrc run
--whole-overlap``'s window), so the larger window holds the smaller one.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from pipeline.dask_settings import use_dask_settings
from pipeline.formats.product import Product
from pipeline.pipelines.stereo import run_pipeline
from pipeline.stages.crop import whole_overlap_window
from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.presets import strip
from pipeline.synthetic.seams import seam_errors

SCALING_WINDOW = (6144, 4096)
"""The window run on one and on two worker processes (six tiles)."""
STAGES = "crop..grid"
"""The tiled chain (the stages after grid hold a DEM in memory)."""
SAMPLE_S = 0.25
SCALING_ROUNDS = 5
"""Rounds of the scaling window: one run on one worker, then one on two (five: on this
host a single round's ratio moved between 1.47 and 1.96 with the same code, 2026-12-25)."""


def run(work: Path | None = None, lines: int = 16000) -> dict:
    """Build the strip (``lines`` long, reused when the work folder has it), run the jobs on
    windows of 12 000 x ``lines`` / 2 and 12 000 x ``lines`` px (twice the pixels); return
    the figures."""
    work = Path(work or tempfile.mkdtemp(prefix="ohrc-bench-scale-"))
    archive = work / f"strip-{lines}"
    if not (archive / "manifest.json").is_file():
        build_archive(strip(lines=lines), archive)
    windows = ((12000, lines // 2), (12000, lines))
    return measure(archive, work, windows, SCALING_WINDOW)


def measure(
    archive: Path,
    work: Path,
    windows: tuple[tuple[int, int], ...],
    scaling_window: tuple[int, int],
    tile_px: int | None = None,
) -> dict[str, Any]:
    """The figures of the module docstring on a built strip archive."""
    labels = sorted((archive / "archive").glob("*/*.xml"))
    nac = sorted((archive / "archive").glob("*/nac_*.tif"))
    base: dict[str, Any] = {"left": str(labels[0]), "right": str(labels[1])}
    if nac:
        base["reference_dtm"] = str(nac[0])
    if tile_px:
        base["tile_px"] = tile_px
    overlap = whole_overlap_window(Product.open(labels[0]), Product.open(labels[1]))
    truth = next((archive / "truth").iterdir())
    figures: dict[str, Any] = {"overlap_window": overlap.as_list(), "cores": _cores()}
    # first, while the host's page cache holds little: with the large windows' outputs in
    # it (12 GB at 16 000 lines) a two-worker run took 93.6 s against 82.1 s once they
    # were deleted, the one-worker run 130.8 against 127.4 s (2026-12-24, same hour)
    scaling_figures = scaling(
        {**base, "left_window": _window(overlap.as_list(), *scaling_window)}, work
    )
    for width, height in windows:
        spec = {**base, "left_window": _window(overlap.as_list(), width, height)}
        name = f"{width}x{height}"
        figures[name] = job_figures(spec, work / name, workers=2)
        figures[name]["seams"] = seam_errors(work / name, truth)
    sizes = [f"{w}x{h}" for w, h in windows]
    if len(sizes) == 2:
        peaks = [figures[s]["peak_rss_gb"]["max"] for s in sizes]
        figures["peak_growth"] = peaks[1] / peaks[0] - 1
    figures["scaling"] = scaling_figures
    return figures


def scaling(spec: dict, work: Path) -> dict[str, Any]:
    """The job on one worker process and on two, in ``SCALING_ROUNDS`` rounds of one run
    each, back to back, after one untimed run: the speed-up is the median of the rounds'
    ratios (this host's speed moves by up to a quarter from one minute to the next, a
    ratio of neighbouring runs much less); also the best seconds of each and their ratio,
    every run's seconds and DEM digest, and whether every run gave the same DEM. Each
    run's job folder (under ``work``) is deleted once its figures are taken: eleven runs
    of the 6 144 x 4 096 window wrote 12 GB, and the outputs of earlier runs in the page
    cache slowed later ones (see ``measure``)."""
    runs: dict[int, list[dict[str, Any]]] = {1: [], 2: []}
    # untimed: on a fresh install the first job compiles the kernels into numba's cache,
    # which would slow that round's one-worker run alone (81 against 63-67 s, 2026-12-25)
    _figures_then_delete(spec, work / "scaling-warm-up", workers=2)
    for round_ in range(SCALING_ROUNDS):
        for n in runs:
            job = work / f"scaling-{n}-{round_}"
            runs[n].append(_figures_then_delete(spec, job, workers=n))
    best = {n: min(done, key=lambda r: r["seconds"]) for n, done in runs.items()}
    ratios = [one["seconds"] / two["seconds"] for one, two in zip(runs[1], runs[2])]
    return {
        "window": spec["left_window"][2:],
        "seconds": {n: r["seconds"] for n, r in best.items()},
        "runs_seconds": {n: [r["seconds"] for r in done] for n, done in runs.items()},
        "stage_seconds": {n: r["stage_seconds"] for n, r in best.items()},
        "round_speedups": ratios,
        "speedup": statistics.median(ratios),
        "best_speedup": best[1]["seconds"] / best[2]["seconds"],
        "runs_dem_sha256": {n: [r["dem_sha256"] for r in done] for n, done in runs.items()},
        "identical_dem": len({r["dem_sha256"] for done in runs.values() for r in done}) == 1,
    }


def _figures_then_delete(spec: dict, job: Path, workers: int) -> dict[str, Any]:
    figures = job_figures(spec, job, workers)
    shutil.rmtree(job)
    return figures


def _window(overlap: list[int], width: int, height: int) -> list[int]:
    x, y, w, h = overlap
    return [x, y, min(width, w), min(height, h)]


def job_figures(spec: dict, job: Path, workers: int) -> dict[str, Any]:
    """Run the tiled chain of one job on ``workers`` worker processes: wall seconds, Mpx
    per core-hour (left window pixels / (seconds x processes' cores)), peak RSS (GB) of the
    job process and of each worker, tiles, and the DEM's digest."""
    from distributed import Client, LocalCluster

    os.environ["NUMBA_NUM_THREADS"] = "1"  # each worker process computes on one core
    use_dask_settings()
    try:
        with (
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True) as cluster,
            Client(cluster, set_as_default=False) as client,
            MemorySampler() as memory,
        ):
            started = time.perf_counter()
            results = run_pipeline(spec, job, selection=STAGES, client=client)
            seconds = time.perf_counter() - started
    finally:
        os.environ.pop("NUMBA_NUM_THREADS")
    pixels = spec["left_window"][2] * spec["left_window"][3]
    return {
        "window": spec["left_window"],
        "workers": workers,
        "seconds": seconds,
        "stage_seconds": {k: v["seconds"] for k, v in results.items()},
        "mpx_per_core_hour": pixels / 1e6 / (seconds * workers / 3600),
        "peak_rss_gb": memory.peaks(),
        "tiles": results["stereo"]["figures"]["tiles"],
        "valid_fraction": results["grid"]["figures"]["valid_fraction"],
        "dem_sha256": hashlib.sha256((job / "60-grid" / "dem.tif").read_bytes()).hexdigest(),
    }


def _cores() -> int:
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


class MemorySampler:
    """Peak resident memory of this process and of every process below it, sampled every
    ``SAMPLE_S`` in a thread while the block runs."""

    def __enter__(self) -> MemorySampler:
        import psutil

        self._me = psutil.Process()
        self._peaks: dict[int, tuple[str, int]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self) -> None:
        import psutil

        while not self._stop.is_set():
            for process in [self._me, *self._me.children(recursive=True)]:
                try:
                    rss = process.memory_info().rss
                    role = "job" if process.pid == self._me.pid else "worker"
                except psutil.Error:
                    continue
                if rss > self._peaks.get(process.pid, ("", 0))[1]:
                    self._peaks[process.pid] = (role, rss)
            self._stop.wait(SAMPLE_S)

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def peaks(self) -> dict[str, float]:
        """GB: the job process's peak, the largest worker's, and the largest of all."""
        job = [rss for role, rss in self._peaks.values() if role == "job"]
        workers = [rss for role, rss in self._peaks.values() if role == "worker"]
        return {
            "job": max(job, default=0) / 2**30,
            "worker_max": max(workers, default=0) / 2**30,
            "max": max([*job, *workers], default=0) / 2**30,
        }


def table(figures: dict[str, Any]) -> str:
    """The figures as the README's Performance rows."""
    rows = ["window | tiles | seconds | Mpx/core-hour | peak RSS job / worker GB | seam NMAD"]
    for key, value in figures.items():
        if isinstance(value, dict) and "peak_rss_gb" in value:
            seams = value["seams"]
            rows.append(
                f"{key} | {value['tiles']} | {value['seconds']:.0f} | "
                f"{value['mpx_per_core_hour']:.0f} | {value['peak_rss_gb']['job']:.2f} / "
                f"{value['peak_rss_gb']['worker_max']:.2f} | near {seams['near_nmad_m']:.3f} m, "
                f"away {seams['away_nmad_m']:.3f} m"
            )
    scaling = figures["scaling"]
    rows.append(
        f"scaling {scaling['window']}: 1 worker {scaling['seconds'][1]:.0f} s, 2 workers "
        f"{scaling['seconds'][2]:.0f} s (best runs), speed-up {scaling['speedup']:.2f} (median "
        f"of the rounds' {', '.join(f'{r:.2f}' for r in scaling['round_speedups'])}), "
        f"identical DEM {scaling['identical_dem']}"
    )
    if "peak_growth" in figures:
        rows.append(
            f"peak growth from the smaller window to the larger: {figures['peak_growth']:+.1%}"
        )
    return "\n".join(rows)
