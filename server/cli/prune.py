"""``ohrc prune --older-than DAYS``: delete finished jobs that ended more than DAYS days
ago, each with its job folder (one at a time, as ``DELETE /api/jobs/{id}`` does)."""

from __future__ import annotations

import argparse
import json
from datetime import timedelta

from server.cli.pairs import catalog_session
from server.core.models import utc_now
from server.core.settings import Settings
from server.jobs import queue
from server.jobs.files import folder_bytes, job_folder


def add_prune_command(commands: argparse._SubParsersAction, settings_from_args) -> None:
    """Add ``ohrc prune`` to the subcommands; ``settings_from_args`` resolves --data-dir."""
    prune = commands.add_parser("prune", help="delete old finished jobs and their folders")
    prune.add_argument(
        "--older-than",
        type=_days,
        required=True,
        metavar="DAYS",
        help="jobs that finished more than DAYS days ago (fractions allowed)",
    )
    prune.add_argument(
        "--state",
        action="append",
        choices=queue.FINISHED,
        help="only jobs in this state (repeatable; default every finished state)",
    )
    prune.add_argument("--dry-run", action="store_true", help="list the jobs, delete nothing")
    prune.add_argument("--data-dir", help="data directory (default $OHRC_DATA_DIR or ./data)")
    prune.add_argument("--json", action="store_true", help="print the result as JSON")
    prune.set_defaults(command=lambda args: cmd_prune(args, settings_from_args(args)))


def _days(text: str) -> float:
    try:
        days = float(text)
    except ValueError:
        days = -1.0
    if not 0 <= days < 1e5:
        raise argparse.ArgumentTypeError(f"{text!r}: give a number of days, 0 or more")
    return days


def cmd_prune(args: argparse.Namespace, settings: Settings) -> int:
    """Delete (or with --dry-run list) the matching jobs; a job that changed state in the
    meantime (retried) is skipped and said so."""
    states = tuple(args.state or queue.FINISHED)
    cutoff = utc_now() - timedelta(days=args.older_than)
    removed, skipped = [], []
    with catalog_session(settings) as session:
        for job in queue.finished_before(session, cutoff, states):
            if args.dry_run:
                size = folder_bytes(job_folder(settings.data_dir, job.id))
                removed.append(queue.Removed(job.id, job.state, job.finished_at, size))
                continue
            try:
                removed.append(queue.remove(session, job.id, settings.data_dir, states))
            except (queue.JobNotFound, queue.JobStateError) as exc:
                skipped.append({"id": job.id, "reason": str(exc)})
    result = {
        "dry_run": args.dry_run,
        "older_than_days": args.older_than,
        "states": list(states),
        "jobs": [_record(r) for r in removed],
        "bytes": sum(r.bytes for r in removed),
        "skipped": skipped,
    }
    print(json.dumps(result, indent=2) if args.json else _table(result))
    return 0


def _record(removed: queue.Removed) -> dict:
    return {
        "id": removed.id,
        "state": removed.state,
        "bytes": removed.bytes,
        "finished_at": removed.finished_at.isoformat() if removed.finished_at else None,
    }


def _table(result: dict) -> str:
    """The jobs as an aligned table, then one summary line (and the skipped jobs)."""
    lines = [f"{'JOB':32}  {'STATE':9}  {'FINISHED (UTC)':19}  SIZE"]
    for job in result["jobs"]:
        ended = (job["finished_at"] or "-")[:19].replace("T", " ")
        lines.append(f"{job['id']:32}  {job['state']:9}  {ended:19}  {job['bytes'] / 1e6:.1f} MB")
    verb = "would delete" if result["dry_run"] else "deleted"
    lines.append(
        f"{verb} {len(result['jobs'])} jobs finished more than "
        f"{result['older_than_days']:g} days ago ({result['bytes'] / 1e6:.1f} MB)"
    )
    lines += [f"skipped {s['id']}: {s['reason']}" for s in result["skipped"]]
    return "\n".join(lines)
