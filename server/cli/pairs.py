"""``ohrc pairs``: the best stereo pair candidates of the catalog, as a table shaped like the
source study's geometry table (location, B/H, convergence angle, expected DEM resolution)
plus the score, or as JSON."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

from sqlalchemy.orm import Session

from server.core.db import make_engine, make_sessionmaker, upgrade_to_head
from server.core.settings import Settings

if TYPE_CHECKING:  # the schemas import the pipeline's stages (open3d: seconds)
    from server.api.schemas import PairPage


def add_pairs_command(commands: argparse._SubParsersAction, settings_from_args) -> None:
    """Add ``ohrc pairs`` to the subcommands; ``settings_from_args`` resolves --data-dir."""
    pairs = commands.add_parser("pairs", help="list the best stereo pair candidates")
    pairs.add_argument("--data-dir", help="data directory (default $OHRC_DATA_DIR or ./data)")
    pairs.add_argument(
        "--site",
        type=_site,
        metavar="LON,LAT",
        help="only pairs whose common footprint covers this point (degrees)",
    )
    pairs.add_argument(
        "--top",
        type=int,
        default=20,
        metavar="N",
        help="how many pairs, best score first (default 20)",
    )
    pairs.add_argument("--all", action="store_true", help="rejected pairs too")
    pairs.add_argument(
        "--rebuild", action="store_true", help="recompute every pair's geometry first"
    )
    pairs.add_argument("--json", action="store_true", help="print the page of pairs as JSON")
    pairs.set_defaults(command=lambda args: cmd_pairs(args, settings_from_args(args)))


def _site(text: str) -> str:
    """The site as the API's ``site`` query parameter takes it (checked now)."""
    from server.catalog.pair_listing import site_box

    try:
        site_box(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc
    return text


@contextmanager
def catalog_session(settings: Settings) -> Iterator[Session]:
    """A session on the settings' catalog, migrated to the newest schema."""
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            yield session
    finally:
        engine.dispose()


def cmd_pairs(args: argparse.Namespace, settings: Settings) -> int:
    """Print the top pairs (candidates unless --all) by score."""
    from server.api.routers.pairs import PairQuery, list_pairs  # the pipeline's stages
    from server.catalog.pairs import rebuild_pairs  # the camera models (numba: a second)

    if args.top < 1:
        print("ohrc pairs: --top must be at least 1", file=sys.stderr)
        return 2
    with catalog_session(settings) as session:
        if args.rebuild:
            rebuild_pairs(session)
        query = PairQuery(
            site=args.site, limit=min(args.top, 1000), status="all" if args.all else "candidate"
        )
        page = list_pairs(session, query)
    print(page.model_dump_json(indent=2) if args.json else format_pairs(page))
    return 0


def format_pairs(page: PairPage) -> str:
    """The pairs as an aligned table: location, products, B/H, convergence (direct and
    2 arctan(B/H / 2)), expected DEM resolution, score, geometry source, flags."""
    header = (
        "LOCATION",
        "LEFT",
        "RIGHT",
        "B/H",
        "CONV",
        "APPROX",
        "DEM RES",
        "SCORE",
        "GEOMETRY",
        "FLAGS",
    )
    rows = [header] + [
        (
            _location(p.centroid_lon, p.centroid_lat),
            p.left_id,
            p.right_id,
            f"{p.b_over_h:.3f}",
            f"{p.convergence_deg:.1f}",
            f"{p.convergence_approx_deg:.1f}",
            f"{p.dem_posting_m:.2f} m",
            f"{p.score:.2f}",
            p.geometry_source,
            "; ".join(p.flags) or "-",
        )
        for p in page.items
    ]
    widths = [max(len(row[i]) for row in rows) for i in range(len(header) - 1)]
    lines = [
        "  ".join([*(cell.ljust(w) for cell, w in zip(row, widths)), row[-1]]).rstrip()
        for row in rows
    ]
    shown = f"{len(page.items)} of {page.total} pairs" if page.items else "no pairs"
    return "\n".join([*lines, shown])


def _location(lon: float, lat: float) -> str:
    """``69.0S 32.0E`` style, longitudes 0..360 east."""
    return f"{abs(lat):.1f}{'S' if lat < 0 else 'N'} {lon % 360.0:.1f}E"
