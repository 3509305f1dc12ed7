"""What a job runs, and the child process it runs in.

Each job runs in its own process, forked from a multiprocessing fork server that has
imported the pipeline once, so a job starts in milliseconds. A process per job keeps each
job's log, memory and failures apart, and lets the worker stop a job that does not notice
its cancellation. On Linux the process is killed when its parent goes (``PR_SET_PDEATHSIG``),
so a worker killed outright leaves no job running behind it.

The child reports to its worker through a pipe: ``("progress", stage, stage_fraction,
overall)`` messages, then one ``("outcome", state, stage, message)``.
"""
from __future__ import annotations

import ctypes
import functools
import logging
import multiprocessing
import os
import signal
import sys
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from pipeline.errors import OhrcError
from pipeline.stage import Cancelled, Stage, StageError
from server.jobs.files import JOB_BASE_BYTES, append_log, estimated_job_bytes
from server.models import job_kind

Runner = Callable[..., dict[str, dict[str, Any]]]
"""``run(spec, job_dir, *, selection, progress, cancelled, client)``, as
``pipeline.pipelines.stereo.run_pipeline``; it must be picklable (a module-level function or a
``functools.partial`` of one)."""

PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class JobPipeline:
    """The stages jobs run (names and folders, for validation and the job detail), the
    spec validation, the function that runs them in the job process, the module that
    defines them (which the job processes' fork server imports once), and the disk a
    job's folder will need (bytes, from its spec)."""

    stages: tuple[Stage, ...]
    validate: Callable[[dict[str, Any]], dict[str, Any]]
    run: Runner
    module: str = "pipeline.pipelines.stereo"
    disk_bytes: Callable[[dict[str, Any]], int] = estimated_job_bytes

    @property
    def folders(self) -> dict[str, str]:
        """Stage name -> folder in the job directory."""
        return {stage.name: stage.folder for stage in self.stages}


def default_pipeline() -> JobPipeline:
    """The stereo pipeline of ``pipeline.pipelines.stereo``."""
    from pipeline.pipelines.stereo import STAGES, run_pipeline, validate_spec

    return JobPipeline(tuple(STAGES), validate_spec, run_pipeline)


def mosaic_job_bytes(spec: dict[str, Any]) -> int:
    """Disk the folder of a mosaic job will need (bytes): its rasters' and the base figure."""
    from pipeline.pipelines.mosaic import estimated_bytes

    return JOB_BASE_BYTES + estimated_bytes(spec)


@functools.cache
def mosaic_pipeline() -> JobPipeline:
    """The mosaic pipeline of ``pipeline.pipelines.mosaic`` (imported when first needed: job
    processes of stereo jobs never load it)."""
    from pipeline.pipelines import mosaic

    return JobPipeline(mosaic.STAGES, mosaic.validate_mosaic_spec, mosaic.run_mosaic,
                       mosaic.__name__, mosaic_job_bytes)


def kind_pipeline(spec: dict[str, Any]) -> JobPipeline | None:
    """The pipeline of a job of another kind than stereo, None for a stereo job: a mosaic
    job runs ``mosaic_pipeline`` whichever stereo pipeline the worker or the app was given."""
    if job_kind(spec) != "mosaic":
        return None
    return mosaic_pipeline()


def pipeline_of(spec: dict[str, Any], stereo: JobPipeline) -> JobPipeline:
    """The pipeline that runs (and describes) a job of ``spec``; ``stereo`` for a stereo job."""
    return kind_pipeline(spec) or stereo


def process_context(module: str) -> multiprocessing.context.BaseContext:
    """The multiprocessing context of job processes: a fork server preloading ``module``
    and what the main script needs (the first call decides), else spawn."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([module, *_main_modules()])
    return context


def _main_modules() -> list[str]:
    """Modules the main script imports: each job process runs it again (as
    ``__mp_main__``), which must cost nothing (``ohrc`` imports ``server.cli``)."""
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    if spec is not None:  # python -m NAME
        return [] if spec.name.endswith("__main__") else [spec.name]
    names = {getattr(value, "__module__", None) for value in vars(main or object).values()
             if callable(value)}
    return sorted(name for name in names if isinstance(name, str) and name != "__main__"
                  and name in sys.modules and name != "builtins")


def start_job_server(pipeline: JobPipeline) -> None:
    """Start the fork server and wait until it has imported the pipeline (seconds), by
    running an empty process through it, so that the first job starts as fast as the rest."""
    process = process_context(pipeline.module).Process(target=_nothing, name="ohrc-warm-up")
    process.start()
    process.join()


def _nothing() -> None:
    """The warm-up process's work."""


def child_main(run: Runner, spec: dict[str, Any], job_dir: str, selection: str | None,
               pipe: Connection, cancel: Any, dask_address: str | None, nice: int) -> None:
    """Entry point of a job process: run the job at niceness ``nice``, send progress and
    then the outcome."""
    _die_with_parent()
    lower_priority(nice)
    logging.getLogger("ohrc.pipeline").setLevel(logging.INFO)
    client = None

    def progress(stage: str, fraction: float, overall: float) -> None:
        pipe.send(("progress", stage, fraction, overall))

    try:
        if dask_address:
            from server.jobs.dask_client import connect

            client = connect(dask_address)
        run(spec, Path(job_dir), selection=selection, progress=progress,
            cancelled=cancel.is_set, client=client)
        outcome = ("succeeded", None, None)
    except Cancelled as exc:
        outcome = ("cancelled", None, str(exc))
    except StageError as exc:
        outcome = ("failed", exc.stage, str(exc))
    except (OhrcError, OSError) as exc:
        outcome = ("failed", None, str(exc))
    except Exception as exc:  # a bug: keep the traceback in the job's log
        append_log(Path(job_dir), traceback.format_exc().rstrip(), "ERROR")
        outcome = ("failed", None, f"{type(exc).__name__}: {exc}")
    finally:
        if client is not None:
            client.close()
    pipe.send(("outcome", *outcome))
    pipe.close()


def lower_priority(nice: int) -> None:
    """Set the niceness of this process's threads to ``nice`` (Linux keeps one per thread;
    threads started later inherit it). Absolute, so calling it twice changes nothing; a
    priority already lower is kept (raising it would need privileges)."""
    if not hasattr(os, "setpriority"):
        return
    tasks = Path("/proc/self/task")
    threads = [int(name) for name in os.listdir(tasks)] if tasks.is_dir() else [0]
    for thread in threads:
        try:
            current = os.getpriority(os.PRIO_PROCESS, thread)
            os.setpriority(os.PRIO_PROCESS, thread, max(nice, current))
        except ProcessLookupError:  # the thread ended meanwhile
            continue


def _die_with_parent() -> None:
    """Leave SIGTERM and SIGINT to the worker (which stops its jobs in order, even when a
    signal reaches the whole process group), and ask Linux to kill this process when its
    parent dies; exit if it is already gone."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() == 1:
        os._exit(1)
