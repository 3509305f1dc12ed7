"""``ohrc worker``: a job worker in the foreground until SIGTERM or SIGINT (Ctrl-C).

Started jobs are asked to stop at their next tile and go back to the queue, where any
worker resumes them from their finished stages.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from dataclasses import replace

from server.core.db import upgrade_to_head
from server.core.settings import Settings
from server.jobs.pipelines import JobPipeline


def add_worker_command(commands: argparse._SubParsersAction, settings_from_args) -> None:
    """Add ``ohrc worker`` to the subcommands; ``settings_from_args`` resolves --data-dir."""
    worker = commands.add_parser("worker", help="run queued jobs until stopped")
    _add_options(worker)
    worker.set_defaults(command=lambda args: cmd_worker(args, settings_from_args(args)))


def worker_parser() -> argparse.ArgumentParser:
    """The options of ``ohrc worker`` as a parser of its own."""
    parser = argparse.ArgumentParser(prog="ohrc worker", description="run queued jobs")
    _add_options(parser)
    return parser


def _add_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data-dir", help="data directory (default $OHRC_DATA_DIR or ./data)")
    parser.add_argument(
        "--concurrency",
        type=_positive,
        metavar="N",
        help="jobs run at once (default $OHRC_WORKER_CONCURRENCY or 1)",
    )


def _positive(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give a whole number of at least 1")
    return int(text)


def cmd_worker(
    args: argparse.Namespace, settings: Settings, pipeline: JobPipeline | None = None
) -> int:
    """Migrate the database, then claim and run jobs (of ``pipeline``, by default the
    stereo pipeline) until a signal stops the worker."""
    from server.jobs.worker import Worker  # Dask: imported by this command only

    if args.concurrency:
        settings = replace(settings, jobs=replace(settings.jobs, concurrency=args.concurrency))
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    upgrade_to_head(settings.database_url)
    logging.getLogger("server.jobs").setLevel(logging.INFO)
    worker = Worker(settings, pipeline)
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: worker.stop())
    print(
        f"worker {worker.id}: waiting for jobs in {settings.data_dir} (up to "
        f"{settings.jobs.concurrency} at once); stop with Ctrl-C or SIGTERM",
        file=sys.stderr,
        flush=True,
    )
    worker.run()
    return 0
