"""The ``ohrc`` command line: ``demo``, ``serve``, ``ingest`` and ``synth`` here, the other
commands one module each (``pairs``, ``prune``, ``bench``, ``camera``, ``mosaic``,
``report``, ``run``, ``worker``). ``python -m server.cli`` runs it too.

Results go to standard output (a readable table, or JSON with ``--json``), logs to standard
error. Exit status 0 on success, 1 when some files failed, 2 when the command could not run.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from sqlalchemy import func, select

from pipeline.errors import OhrcError
from server.cli.bench import add_bench_command
from server.cli.camera import add_camera_command
from server.cli.mosaic import add_mosaic_command
from server.cli.pairs import add_pairs_command
from server.cli.prune import add_prune_command
from server.cli.report import add_report_command
from server.cli.run import add_run_command
from server.cli.worker import add_worker_command
from server.core.access import AccessConfigError, check_listen_host
from server.core.db import make_engine, make_sessionmaker, upgrade_to_head
from server.core.models import Product
from server.core.paths import PathRefused
from server.core.settings import Settings, SettingsError

if TYPE_CHECKING:  # the ingestion imports the camera models (numba: a second)
    from server.catalog.ingest import IngestReport

log = logging.getLogger("ohrc")


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``ohrc`` command and return its exit status."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        stream=sys.stderr,
        format="%(levelname)s %(name)s: %(message)s",
        level=logging.INFO if args.verbose else logging.WARNING,
    )
    for handler in logging.getLogger().handlers:  # the job log keeps INFO; stderr follows -v
        handler.setLevel(logging.INFO if args.verbose else logging.WARNING)
    try:
        return args.command(args)
    except (PathRefused, SettingsError, AccessConfigError, OhrcError, OSError) as exc:
        print(f"ohrc {args.name}: {exc}", file=sys.stderr)
        return 2


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with one subcommand per implemented command."""
    parser = argparse.ArgumentParser(prog="ohrc", description="OHRC DEM Studio")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress to stderr")
    commands = parser.add_subparsers(dest="name", required=True, metavar="COMMAND")

    serve = commands.add_parser("serve", help="run the web application")
    _add_server_options(serve)
    serve.set_defaults(command=cmd_serve)

    ingest = commands.add_parser("ingest", help="add archive files and folders to the catalog")
    ingest.add_argument(
        "paths",
        nargs="+",
        metavar="PATH",
        help="file, folder (recursive) or a download's zip (unpacked into the "
        "first archive root, else <data dir>/archive)",
    )
    ingest.add_argument("--data-dir", help="data directory (default $OHRC_DATA_DIR or ./data)")
    ingest.add_argument(
        "--kernels",
        metavar="DIR",
        help="SPICE kernels (a folder in any layout or a .tm meta-kernel) to "
        "build the cameras of products without an ISD (default "
        "$OHRC_KERNELS; without them, from each product's .oat file)",
    )
    ingest.add_argument("--json", action="store_true", help="print the report as JSON")
    ingest.set_defaults(command=cmd_ingest)

    demo = commands.add_parser("demo", help="build the demo archive if absent, ingest it, serve")
    _add_server_options(demo)
    demo.set_defaults(command=cmd_demo)

    synth = commands.add_parser("synth", help="build a synthetic OHRC archive with known truth")
    synth.add_argument("out", metavar="OUT", help="output folder (archive/, truth/, manifest.json)")
    synth.add_argument(
        "--preset",
        required=True,
        metavar="NAME",
        help="tiny (tests, seconds), demo (the app's default), paper (benchmarks), "
        "strip (two 12 000 x 8 000 images, the scale benchmarks' input; minutes)",
    )
    synth.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    synth.add_argument("--json", action="store_true", help="print the manifest as JSON")
    synth.set_defaults(command=cmd_synth)

    add_camera_command(commands, settings_from_args)
    add_pairs_command(commands, settings_from_args)
    add_run_command(commands, settings_from_args)
    add_bench_command(commands)
    add_mosaic_command(commands)
    add_report_command(commands)
    add_worker_command(commands, settings_from_args)
    add_prune_command(commands, settings_from_args)
    return parser


def _add_server_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data-dir", help="data directory (default $OHRC_DATA_DIR or ./data)")
    parser.add_argument("--host", help="interface to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="port to listen on (default 8000)")
    parser.add_argument(
        "--no-worker",
        action="store_true",
        help="run no job worker in the server (jobs wait for `ohrc worker`)",
    )


def settings_from_args(args: argparse.Namespace) -> Settings:
    """Environment settings, overridden by the command's --data-dir, --host and --port."""
    settings = Settings.from_env(data_dir=args.data_dir)
    overrides = {key: getattr(args, key, None) for key in ("host", "port")}
    return replace(settings, **{k: v for k, v in overrides.items() if v is not None})


def run_ingest(
    settings: Settings,
    paths: Sequence[str | Path],
    roots: Sequence[Path],
    kernels: str | Path | None = None,
) -> IngestReport:
    """Migrate the catalog database and ingest ``paths`` into it, building missing cameras
    from ``kernels`` (default: the settings' kernels) or the products' ``.oat`` files and
    unpacking zips into the settings' unpack root (progress on stderr); a catalog with
    products but no pair table yet (made before pairs were ranked) gets its pairs built; a
    path outside ``roots`` raises PathRefused, a folder without kernels CameraError."""
    from server.catalog.browse import browse_folder
    from server.catalog.ingest import ingest_paths
    from server.catalog.pairs import count_pairs, rebuild_pairs
    from server.catalog.product_camera import CameraBuilder

    settings.data_dir.mkdir(parents=True, exist_ok=True)
    cameras = CameraBuilder.open(settings.data_dir, kernels or settings.kernels)
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            report = ingest_paths(
                session,
                paths,
                roots,
                browse_dir=browse_folder(settings.data_dir),
                cameras=cameras,
                unpack_root=settings.unpack_root,
                progress=_progress,
            )
            if (
                count_pairs(session).pairs == 0
                and session.execute(select(func.count()).select_from(Product)).scalar_one() > 1
            ):
                rebuild_pairs(session)
            return report
    finally:
        engine.dispose()


def format_report(report: IngestReport) -> str:
    """The report as an aligned text table followed by the count per status."""
    header = ("STATUS", "KIND", "PRODUCT", "PATH", "MESSAGE")
    rows = [header] + [
        (line.status, line.kind, line.product_id or "-", line.path, line.message)
        for line in report.lines
    ]
    widths = [max(len(row[i]) for row in rows) for i in range(len(header) - 1)]
    text = [
        "  ".join([*(cell.ljust(w) for cell, w in zip(row, widths)), row[-1]]).rstrip()
        for row in rows
    ]
    counts = ", ".join(f"{n} {status}" for status, n in sorted(report.counts.items()))
    return "\n".join([*text, counts or "no files to ingest"])


def cmd_ingest(args: argparse.Namespace) -> int:
    """``ohrc ingest PATH...``: the given paths become archive roots for this call."""
    settings = settings_from_args(args)
    roots = (*settings.allowed_roots, *(Path(p).resolve() for p in args.paths))
    report = run_ingest(settings, args.paths, roots, args.kernels)
    if args.json:
        from server.api.schemas import IngestReportOut  # imports the pipeline's stages

        print(IngestReportOut.model_validate(report).model_dump_json(indent=2))
    else:
        print(format_report(report))
    if report.errors:
        print(
            f"ohrc ingest: {len(report.errors)} of {len(report.lines)} files failed "
            "(see the report)",
            file=sys.stderr,
        )
        return 1
    return 0


def cmd_serve(args: argparse.Namespace) -> int:
    """``ohrc serve``: run the web application with uvicorn until interrupted."""
    serve(settings_from_args(args), worker=not args.no_worker)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """``ohrc demo``: build the demo archive in the data directory unless it is there,
    ingest ``<data-dir>/archive`` (unchanged files are skipped), then serve."""
    settings = settings_from_args(args)
    check_listen_host(settings.host, settings.api_tokens)  # before minutes of building
    if not (settings.data_dir / "manifest.json").is_file():
        from pipeline.synthetic.archive import build_archive  # seconds to import
        from pipeline.synthetic.presets import preset

        print(f"building the demo archive in {settings.data_dir} ...", file=sys.stderr)
        build_archive(preset("demo"), settings.data_dir, progress=_progress)
    report = run_ingest(settings, [settings.data_dir / "archive"], settings.allowed_roots)
    print(format_report(report))
    serve(settings, worker=not args.no_worker)
    return 0


def cmd_synth(args: argparse.Namespace) -> int:
    """``ohrc synth OUT --preset NAME``: progress on stderr, a summary (or JSON) on stdout."""
    from pipeline.synthetic.archive import build_archive  # seconds to import
    from pipeline.synthetic.presets import preset

    manifest = build_archive(preset(args.preset, args.seed), Path(args.out), progress=_progress)
    if args.json:
        print(json.dumps(manifest, indent=2))
        return 0
    build = manifest["build"]
    print(
        f"{len(manifest['images'])} images at {len(manifest['sites'])} sites in {args.out} "
        f"({build['seconds']:.1f} s, {build['megapixels_per_second']:.2f} Mpx/s)"
    )
    print(f"{'LEFT':44}  {'RIGHT':44}  {'B/H':>5}  {'CONV':>5}  OVERLAP")
    for pair in manifest["pairs"]:
        print(
            f"{pair['left']:44}  {pair['right']:44}  {pair['b_over_h']:5.3f}  "
            f"{pair['convergence_deg']:5.1f}  {pair['overlap']:.2f}"
        )
    return 0


def _progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def serve(settings: Settings, worker: bool = True) -> None:
    """Serve the application on the settings' host and port, with an embedded job worker
    unless ``worker`` is false; a host beyond loopback needs an access token."""
    check_listen_host(settings.host, settings.api_tokens)
    import uvicorn

    from server.api.app import create_app  # the routers import the whole pipeline
    from server.core.admission import UVICORN_OPTIONS

    uvicorn.run(
        create_app(settings, worker=worker, reload_tokens=True),
        host=settings.host,
        port=settings.port,
        **UVICORN_OPTIONS,
    )
