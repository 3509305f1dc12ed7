"""``ohrc camera LABEL...``: write each product's camera (an ALE-format ISD) without ISIS,
from SPICE kernels (``--kernels``) or the product's orbit and attitude file (``--oat``, or
found beside the label or in the download's ``miscellaneous/`` folder)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from server.core.settings import Settings

ADVICE = (
    "Give the mission's SPICE kernels (--kernels DIR or OHRC_KERNELS) or the product's "
    ".oat orbit and attitude file (--oat FILE)"
)


def add_camera_command(
    commands: argparse._SubParsersAction,
    settings_from_args: Callable[[argparse.Namespace], Settings],
) -> None:
    """Add ``ohrc camera`` to the subcommands (docs/cameras.md)."""
    camera = commands.add_parser("camera", help="build products' cameras (ISDs) without ISIS")
    camera.add_argument("labels", nargs="+", metavar="LABEL", help="PDS4 (.xml) or ISIS label")
    camera.add_argument(
        "--kernels",
        metavar="DIR",
        help="SPICE kernels: a folder in any layout or a .tm meta-kernel "
        "(default $OHRC_KERNELS); without it the .oat file is used",
    )
    camera.add_argument("--oat", metavar="FILE", help="orbit and attitude file (one label)")
    camera.add_argument(
        "--out", metavar="DIR", help="folder for the ISDs (default: beside each label)"
    )
    camera.add_argument(
        "--line-time",
        choices=("label", "span"),
        default="label",
        help="seconds per line: the label's (as ALE) or (stop - start) / lines",
    )
    camera.add_argument(
        "--data-dir",
        help="data directory, where the kernel coverage index "
        "is kept (default $OHRC_DATA_DIR or ./data)",
    )
    camera.add_argument("--json", action="store_true", help="print the report as JSON")
    camera.set_defaults(command=lambda args: cmd_camera(args, settings_from_args(args)))


def cmd_camera(args: argparse.Namespace, settings: Settings) -> int:
    """Build and write every label's camera; exit 1 when some product got none."""
    from pipeline.camera.isd_build import camera_path
    from pipeline.camera.isd_writer import write_isd_json
    from pipeline.camera.sources import build_camera
    from pipeline.camera.spice_kernels import KernelSet, index_file
    from pipeline.errors import OhrcError
    from pipeline.formats.pds4 import read_label

    if args.oat and len(args.labels) > 1:
        print("ohrc camera: --oat names one product's file: give one LABEL", file=sys.stderr)
        return 2
    kernels_root = args.kernels or settings.kernels
    kernels = (
        KernelSet.open(kernels_root, index_file(settings.data_dir, kernels_root))
        if kernels_root
        else None
    )
    out = Path(args.out) if args.out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    for name in args.labels:
        try:
            label = read_label(name)
            camera = build_camera(
                label, kernels, Path(args.oat) if args.oat else None, args.line_time
            )
            path = camera_path(label, out)
            write_isd_json(camera.isd, path)
            rows.append(
                {
                    "label": name,
                    "product_id": label.product_id,
                    "status": "ok",
                    "source": camera.source,
                    "isd": str(path),
                    "report": camera.report,
                }
            )
        except OhrcError as exc:
            rows.append({"label": name, "status": "error", "message": f"{exc}. {ADVICE}"})
    print(json.dumps(rows, indent=2) if args.json else _table(rows))
    failed = sum(row["status"] != "ok" for row in rows)
    if failed:
        print(
            f"ohrc camera: {failed} of {len(rows)} products got no camera (see the report)",
            file=sys.stderr,
        )
    return 1 if failed else 0


def _table(rows: list[dict[str, Any]]) -> str:
    lines = []
    for row in rows:
        if row["status"] == "ok":
            lines.append(f"ok     {row['source']:5}  {row['isd']}")
        else:
            lines.append(f"error         {row['label']}: {row['message']}")
    return "\n".join(lines)
