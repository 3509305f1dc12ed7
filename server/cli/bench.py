"""``ohrc bench NAME``: run a named benchmark; its figures go to stdout (JSON with --json)."""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path

BENCHMARKS = {
    "stereo": "pipeline.bench.stereo",
    "paper": "pipeline.bench.paper",
    "align": "pipeline.bench.align",
    "scale": "pipeline.bench.scale",
    "hazards": "pipeline.bench.hazards",
    "windowed": "pipeline.bench.windowed",
}


def add_bench_command(commands: argparse._SubParsersAction) -> None:
    bench = commands.add_parser("bench", help="run a benchmark and print its figures")
    bench.add_argument(
        "benchmark", metavar="NAME", choices=sorted(BENCHMARKS), help=", ".join(sorted(BENCHMARKS))
    )
    bench.add_argument("--work", metavar="DIR", help="work folder (default: a temporary one)")
    bench.add_argument("--json", action="store_true", help="print only the figures as JSON")
    bench.add_argument(
        "--lines",
        type=int,
        metavar="N",
        help="scale: the strip's length in image lines (default 16000: windows of "
        "12000 x 8000 and 12000 x 16000 px)",
    )
    bench.add_argument(
        "--size",
        type=int,
        metavar="N",
        help="windowed: the synthetic DEM's side in cells (default 20000: 400 M cells)",
    )
    bench.set_defaults(command=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    module = importlib.import_module(BENCHMARKS[args.benchmark])
    if args.lines and args.benchmark != "scale":
        raise SystemExit("ohrc bench: --lines is an option of the scale benchmark only")
    if args.size and args.benchmark != "windowed":
        raise SystemExit("ohrc bench: --size is an option of the windowed benchmark only")
    options = {"lines": args.lines} if args.lines else {"size": args.size} if args.size else {}
    figures = module.run(Path(args.work) if args.work else None, **options)
    if not args.json and hasattr(module, "table"):  # a benchmark with its own table
        print(module.table(figures))
    else:
        print(json.dumps(figures) if args.json else json.dumps(figures, indent=2))
    return 0
