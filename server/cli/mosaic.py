"""``ohrc mosaic OUT DEM...``: several job DEMs (first given on top) blended over an optional
NAC DTM into one GeoTIFF (pipeline.stages.mosaic), with its figures on standard output."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_mosaic_command(commands: argparse._SubParsersAction) -> None:
    """Add ``ohrc mosaic`` to the subcommands."""
    command = commands.add_parser("mosaic", help="blend several DEMs (and a NAC DTM) into one")
    command.add_argument("out", metavar="OUT", help="the mosaic GeoTIFF to write")
    command.add_argument(
        "dems",
        nargs="+",
        metavar="DEM",
        help="DEM GeoTIFFs or job folders (their 75-offset/dem.tif), highest priority first",
    )
    command.add_argument("--nac", metavar="TIF", help="NAC DTM beneath every DEM")
    command.add_argument(
        "--blend-px",
        type=int,
        metavar="N",
        help="blending length in cells (default: the mosaic stage's, "
        "pipeline.stages.mosaic.BLEND_PX)",
    )
    command.add_argument("--json", action="store_true", help="print the figures as JSON")
    command.set_defaults(command=cmd_mosaic)


def dem_path(text: str) -> Path:
    """A DEM file as given, or the aligned DEM of a job folder."""
    path = Path(text)
    return path / "75-offset" / "dem.tif" if path.is_dir() else path


def cmd_mosaic(args: argparse.Namespace) -> int:
    from pipeline.stages.mosaic import BLEND_PX, mosaic  # open3d: imported by this command only

    count = len(args.dems)
    inputs = [(dem_path(text), float(count - index)) for index, text in enumerate(args.dems)]
    blend_px = BLEND_PX if args.blend_px is None else args.blend_px
    figures = mosaic(inputs, Path(args.out), blend_px=blend_px, nac=args.nac)
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    print(
        f"{args.out}: {figures['size'][0]} x {figures['size'][1]} cells at "
        f"{figures['posting_m']:.3f} m, {figures['valid_fraction']:.1%} covered"
    )
    print(f"{'INPUT':60} {'PRIORITY':>8} {'SHARE':>7}")
    for entry in figures["inputs"]:
        print(f"{entry['path'][-60:]:60} {entry['priority']:8.0f} {entry['height_share']:7.1%}")
    for seam in figures["seams"]:
        if "ok" in seam:
            print(
                f"seam of {Path(seam['input']).name}: mean step {seam['mean_step_m']:.3f} m, "
                f"NMAD {seam['nmad_m']:.3f} m: {'ok' if seam['ok'] else 'VISIBLE'}"
            )
    for warning in figures["warnings"]:
        print(f"warning: {warning}")
    return 0
