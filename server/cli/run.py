"""``ohrc run``: the stereo pipeline on a pair and crop windows, into a job folder."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from pipeline.formats.product import Window
from server.core.db import make_engine, make_sessionmaker, upgrade_to_head
from server.core.models import Product
from server.core.settings import Settings
from server.jobs.dask_client import close_client, get_client
from server.jobs.files import DiskSpaceError, append_log, check_free_space, estimated_job_bytes

OUT_ADVICE = "or give --out a folder on a larger disk"
"""The end of the disk message of ``ohrc run``, whose job folder is --out."""


def add_run_command(commands: argparse._SubParsersAction, settings_from_args) -> None:
    """Add ``ohrc run`` to the subcommands (docs/architecture.md, Layers)."""
    run = commands.add_parser("run", help="run the stereo pipeline on a pair")
    run.add_argument("left", metavar="LEFT", help="catalog product id or PDS4 label path")
    run.add_argument("right", metavar="RIGHT", help="catalog product id or PDS4 label path")
    where = run.add_mutually_exclusive_group(required=True)
    where.add_argument(
        "--left-window",
        type=int,
        nargs=4,
        metavar=("X", "Y", "W", "H"),
        help="left crop window, full-image pixels",
    )
    where.add_argument(
        "--whole-overlap",
        action="store_true",
        help="the left window covering the pair's whole common footprint (through the cameras)",
    )
    run.add_argument(
        "--right-window",
        type=int,
        nargs=4,
        metavar=("X", "Y", "W", "H"),
        help="right crop window (proposed through the cameras when absent)",
    )
    run.add_argument("--reference-dtm", metavar="TIF", help="reference DTM GeoTIFF")
    run.add_argument("--posting", type=float, metavar="M", help="DEM posting in metres")
    run.add_argument("--stages", metavar="FIRST..LAST", help="stages to run (default all)")
    run.add_argument("--tile-px", type=int, metavar="PX", help="tile side (default 2048)")
    run.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="Dask worker processes the tiles run on (0: in this process, one after the "
        "other; default OHRC_DASK_WORKERS or OHRC_DASK_SCHEDULER as for the job queue)",
    )
    run.add_argument("--out", required=True, metavar="DIR", help="job folder")
    run.add_argument("--data-dir", help="data directory, for product ids (default ./data)")
    run.add_argument("--json", action="store_true", help="print every stage's done.json")
    run.set_defaults(command=lambda args: cmd_run(args, settings_from_args(args)))


def cmd_run(args: argparse.Namespace, settings: Settings) -> int:
    """Run the selected stages into the --out job folder, once its disk is checked."""
    from pipeline.pipelines.stereo import run_pipeline  # every stage: open3d, OpenCV... (seconds)

    spec = {
        **product_entries(args.left, "left", settings),
        **product_entries(args.right, "right", settings),
        "left_window": args.left_window,
        "right_window": args.right_window,
        "reference_dtm": args.reference_dtm,
        "posting_m": args.posting,
        "tile_px": args.tile_px,
    }
    spec = {key: value for key, value in spec.items() if value is not None}
    if args.whole_overlap:
        spec["left_window"] = whole_overlap(spec).as_list()
        print(f"whole overlap: left window {spec['left_window']}", file=sys.stderr)
    out = Path(args.out)
    check_disk(spec, out, settings.min_free_bytes)
    jobs = settings.jobs
    if args.workers is not None:
        jobs = replace(jobs, dask_scheduler=None, dask_workers=args.workers)
    client = get_client(jobs)
    try:
        results = run_pipeline(spec, out, selection=args.stages, progress=_progress, client=client)
    finally:
        close_client(client)
    print(file=sys.stderr)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print(f"{'STAGE':12} {'SECONDS':>8}  FIGURES")
        for name, done in results.items():
            figures = ", ".join(
                f"{k}={_short(v)}"
                for k, v in done["figures"].items()
                if not isinstance(v, (dict, list))
            )
            print(f"{name:12} {done['seconds']:8.1f}  {figures}")
    return 0


def whole_overlap(spec: dict) -> Window:
    """The left window of the pair's whole common footprint, at the height the crop stage
    projects windows at."""
    from pipeline.formats.product import open_side
    from pipeline.stages.crop import ground_height, whole_overlap_window

    return whole_overlap_window(
        open_side(spec, "left"), open_side(spec, "right"), ground_height(spec)
    )


def check_disk(spec: dict, out: Path, reserve: int) -> None:
    """Refuse (DiskSpaceError, also kept in the job folder's log) a run whose job folder's
    file system lacks the disk the job needs beyond ``reserve`` bytes."""
    try:
        check_free_space(out, estimated_job_bytes(spec), reserve, OUT_ADVICE)
    except DiskSpaceError as exc:
        append_log(out, f"job failed: {exc}", "ERROR")
        raise


def product_entries(text: str, side: str, settings: Settings) -> dict[str, str]:
    """The spec entries of one side ("left" or "right"): a label path as given, or the
    catalogued label of a product id with the ISD of a camera built at ingest
    (``<side>_camera``)."""
    if Path(text).is_file():
        return {side: text}
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            product = session.get(Product, text)
            if product is None:
                raise FileNotFoundError(f"{text}: neither a label file nor a catalogued product id")
            entries = {side: product.label_path}
            if product.camera is not None and product.camera.built_isd:
                entries[f"{side}_camera"] = product.camera.built_isd
            return entries
    finally:
        engine.dispose()


def _progress(stage: str, fraction: float, overall: float) -> None:
    print(f"\r{stage:12} {fraction:4.0%}   job {overall:4.0%}", end="", file=sys.stderr, flush=True)


def _short(value) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)
