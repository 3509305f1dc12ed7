"""A small real pipeline for the job tests, and a worker process running it.

``read`` reads the left window of a catalogued image, ``smooth`` filters it in bands of
rows (the tiles, mapped over a Dask client when there is one), ``total`` sums the result.
Each stage appends its name, process id and niceness to ``runs.txt`` in the job folder,
so a test can count how often each stage ran, and where. Parameters: ``delay_s`` (sleep
per tile, checking cancellation), ``fail_if_exists`` (the ``smooth`` stage raises while
that file exists), ``band_rows``, ``stubborn`` (tiles ignore cancellation).

Run as ``python -m jobs_pipeline [--data-dir D] [--concurrency N]`` (with this folder on
``PYTHONPATH``), this module is ``ohrc worker`` with that pipeline, in a real process. It
imports little, as the job processes' fork server preloads it.
"""

from __future__ import annotations

import functools
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import OhrcError
from pipeline.formats.image import OhrcImage
from pipeline.formats.pds4 import read_label
from pipeline.parameters import Parameter, ParameterError, resolve
from pipeline.stage import Stage, StageContext, run_stages
from server.jobs.pipelines import JobPipeline


def _record_run(context: StageContext, name: str) -> None:
    with (context.job_dir / "runs.txt").open("a") as runs:
        runs.write(f"{name} {os.getpid()} {os.getpriority(os.PRIO_PROCESS, 0)}\n")


def read_stage(context: StageContext) -> dict[str, Any]:
    """The left window's pixels, as chip.npy."""
    _record_run(context, "read")
    label = read_label(context.spec["left"])
    with OhrcImage.open(label) as image:
        chip = image.read_window(*context.spec["left_window"])
    np.save(context.out / "chip.npy", chip)
    return {"shape": list(chip.shape), "mean_dn": float(chip.mean())}


def smooth_band(chip: np.ndarray, start: int, stop: int) -> np.ndarray:
    """Rows start..stop of a 3 x 3 box filter of the chip (edges repeated)."""
    padded = np.pad(chip.astype(np.float64), 1, mode="edge")
    rows = [
        padded[start + dy : stop + dy, dx : dx + chip.shape[1]]
        for dy in range(3)
        for dx in range(3)
    ]
    return np.mean(rows, axis=0)


def _slow_band(chip: np.ndarray, start: int, stop: int, delay_s: float) -> np.ndarray:
    time.sleep(delay_s)
    return smooth_band(chip, start, stop)


def smooth_stage(context: StageContext) -> dict[str, Any]:
    """The chip box-filtered band by band (serially, or over Dask), as smooth.npy."""
    _record_run(context, "smooth")
    spec = context.spec
    chip = np.load(context.inputs["read"] / "chip.npy")
    step = spec["band_rows"]
    starts = list(range(0, chip.shape[0], step))
    stops = [min(start + step, chip.shape[0]) for start in starts]
    delays = [spec["delay_s"]] * len(starts)
    if context.client is not None:
        tasks = context.client.map(
            _slow_band, [chip] * len(starts), starts, stops, delays, pure=False
        )
    else:
        tasks = [functools.partial(_slow_band, chip, *args) for args in zip(starts, stops, delays)]
    results = []
    for index, task in enumerate(tasks):
        if not spec["stubborn"]:
            context.check_cancelled()
        if spec["fail_if_exists"] and Path(spec["fail_if_exists"]).exists():
            raise OhrcError(f"band {index}: {spec['fail_if_exists']} exists (remove it)")
        results.append(task() if context.client is None else task.result())
        context.report((index + 1) / len(tasks))
    np.save(context.out / "smooth.npy", np.vstack(results))
    return {"bands": len(tasks), "dask": context.client is not None}


def total_stage(context: StageContext) -> dict[str, Any]:
    """The sum of the smoothed chip, as total.json figures."""
    _record_run(context, "total")
    smoothed = np.load(context.inputs["smooth"] / "smooth.npy")
    return {"total": float(smoothed.sum())}


SMOOTH_PARAMETERS = (
    Parameter("band_rows", "integer", 32, "rows per band", minimum=1, maximum=4096),
    Parameter("delay_s", "number", 0.0, "sleep per band", unit="s", minimum=0, maximum=600),
    Parameter("fail_if_exists", "string", "", "fail while this file exists", affects_output=False),
    Parameter("stubborn", "boolean", False, "ignore cancellation", affects_output=False),
)
TEST_STAGES = (
    Stage("read", "10-read", ("left", "left_window"), read_stage),
    Stage("smooth", "20-smooth", (), smooth_stage, SMOOTH_PARAMETERS, needs=("read",)),
    Stage("total", "30-total", (), total_stage, needs=("smooth",)),
)


def validate_test_spec(spec: dict[str, Any]) -> dict[str, Any]:
    """The spec, checked: the labels exist, the parameters are known and well typed."""
    unknown = sorted(
        set(spec)
        - {
            "left",
            "right",
            "left_window",
            "right_window",
            "reference_dtm",
            *(p.name for p in SMOOTH_PARAMETERS),
        }
    )
    if unknown:
        raise ParameterError(unknown[0], f"unknown job parameter(s): {', '.join(unknown)}")
    for name in ("left", "right"):
        if not Path(spec[name]).is_file():
            raise ParameterError(name, f"{name}: no label at {spec[name]}")
    return resolve(SMOOTH_PARAMETERS, spec)


TEST_PIPELINE = JobPipeline(
    TEST_STAGES, validate_test_spec, functools.partial(run_stages, list(TEST_STAGES)), __name__
)


def runs(job_dir: Path) -> list[str]:
    """The stages that ran in the job folder, in order (one line per run)."""
    path = job_dir / "runs.txt"
    return [line.split()[0] for line in path.read_text().splitlines()] if path.exists() else []


def main() -> int:
    """``ohrc worker`` with the test pipeline."""
    from server.cli.worker import cmd_worker, worker_parser
    from server.core.settings import Settings

    args = worker_parser().parse_args()
    return cmd_worker(args, Settings.from_env(data_dir=args.data_dir), TEST_PIPELINE)


if __name__ == "__main__":
    sys.exit(main())
