"""The child process a job runs in (what it runs: ``server.jobs.pipelines``).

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
import logging
import multiprocessing
import os
import signal
import sys
import traceback
from multiprocessing.connection import Connection
from multiprocessing.context import ForkServerContext, SpawnContext
from pathlib import Path
from typing import Any

from pipeline.errors import OhrcError
from pipeline.stage import Cancelled, StageError
from server.jobs.files import append_log
from server.jobs.niceness import lower_priority
from server.jobs.pipelines import JobPipeline, Runner

PR_SET_PDEATHSIG = 1


def process_context(module: str) -> SpawnContext | ForkServerContext:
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
    names = {
        getattr(value, "__module__", None)
        for value in vars(main or object).values()
        if callable(value)
    }
    return sorted(
        name
        for name in names
        if isinstance(name, str)
        and name != "__main__"
        and name in sys.modules
        and name != "builtins"
    )


def start_job_server(pipeline: JobPipeline) -> None:
    """Start the fork server and wait until it has imported the pipeline (seconds), by
    running an empty process through it, so that the first job starts as fast as the rest."""
    process = process_context(pipeline.module).Process(target=_nothing, name="ohrc-warm-up")
    process.start()
    process.join()


def _nothing() -> None:
    """The warm-up process's work."""


def child_main(
    run: Runner,
    spec: dict[str, Any],
    job_dir: str,
    selection: str | None,
    pipe: Connection,
    cancel: Any,
    dask_address: str | None,
    nice: int,
) -> None:
    """Entry point of a job process: run the job at niceness ``nice``, send progress and
    then the outcome."""
    _die_with_parent()
    lower_priority(nice)
    logging.getLogger("ohrc.pipeline").setLevel(logging.INFO)
    client = None
    outcome: tuple[str, str | None, str | None]

    def progress(stage: str, fraction: float, overall: float) -> None:
        pipe.send(("progress", stage, fraction, overall))

    try:
        if dask_address:
            from server.jobs.dask_client import connect

            client = connect(dask_address)
        run(
            spec,
            Path(job_dir),
            selection=selection,
            progress=progress,
            cancelled=cancel.is_set,
            client=client,
        )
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
