"""``ohrc report DIR...``: the report of finished jobs (one region each) as one HTML page,
with the figures as a table on standard output (JSON with --json)."""

from __future__ import annotations

import argparse
import json


def add_report_command(commands: argparse._SubParsersAction) -> None:
    """Add ``ohrc report`` to the subcommands (docs/architecture.md, Layers)."""
    report = commands.add_parser("report", help="HTML report and figures of finished jobs")
    report.add_argument("dirs", nargs="+", metavar="DIR", help="job folder (one per region)")
    report.add_argument(
        "--out",
        default="report.html",
        metavar="HTML",
        help="the HTML page to write (default report.html)",
    )
    report.add_argument("--json", action="store_true", help="print the figures as JSON")
    report.set_defaults(command=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    from pipeline.pipelines.report import build_report  # matplotlib: imported by this command only

    figures = build_report(args.dirs, args.out)
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    print(format_regions(figures))
    print(f"report written to {figures['html']}")
    return 0


def format_regions(figures: dict) -> str:
    """One line per region: B/H, RMSE, std after bias removal, NMAD, void fraction, flags."""
    from pipeline.pipelines.report import validation_note

    lines = [f"{'REGION':16} {'B/H':>6} {'RMSE':>7} {'STD':>7} {'NMAD':>7} {'VOID%':>6}  FLAGS"]
    for r in figures["regions"]:
        native = r["native"] or {}
        flags = [note for note in (validation_note(r),) if note] + (
            ["high void fraction"] if r["void_fraction_high"] else []
        )
        lines.append(
            f"{r['name'][:16]:16} {_number(r['geometry'].get('b_over_h')):>6} "
            f"{_number(native.get('rmse')):>7} "
            f"{_number(native.get('std_after_bias_removal')):>7} "
            f"{_number(native.get('nmad')):>7} {100 * r['void_fraction']:6.1f}  "
            f"{', '.join(flags)}"
        )
    return "\n".join(lines)


def _number(value) -> str:
    return "-" if value is None else f"{value:.3f}"
