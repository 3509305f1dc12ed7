"""Filtered, sorted pages of the pair table, from its columns held in memory.

At 1e5 pairs an SQL query whose filters select a large part of the table scans it twice
(count, then page): 30 to 80 ms on SQLite. The listing instead keeps the columns it has
been asked to filter or sort on as numpy arrays (one set per process and database, in id
order), loaded on first use and dropped when the table's version
(``server.catalog.pairs.table_version``, bumped by every change) moves on; a page then costs a few
milliseconds whatever the filters and sort, and only its rows are read from the database.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sqlalchemy import Boolean, Float, Integer, Row, String, select
from sqlalchemy.orm import Session

from pipeline.geometry.geodesy import LonLatBox
from server.catalog.pairs import table_version
from server.core.models import Pair

NUMERIC_COLUMNS = tuple(
    c.name
    for c in Pair.__table__.columns
    if isinstance(c.type, (Float, Integer)) and c.name != "id"
)
"""Columns with ``<name>_min`` and ``<name>_max`` filters (inclusive)."""
SORT_COLUMNS = tuple(
    c.name for c in Pair.__table__.columns if isinstance(c.type, (Float, Integer, Boolean, String))
)
"""Columns a listing can be sorted on (strings in their lexicographic order)."""
_STRINGS = frozenset(c.name for c in Pair.__table__.columns if isinstance(c.type, String))
_BOX = ("lon_min", "lon_max", "lat_min", "lat_max")
_LOAD_ATTEMPTS = 3


def site_box(text: str) -> LonLatBox:
    """The point box of a site ``"lon,lat"`` (degrees; the longitude taken modulo 360 to
    0..360 east): a pair's common footprint box overlaps it when it contains the point.
    ValueError saying the expected form otherwise."""
    try:
        lon, lat = (float(part) for part in text.split(","))
    except ValueError:
        lon = lat = float("nan")
    if not (np.isfinite(lon) and -90.0 <= lat <= 90.0):
        raise ValueError(
            f"site {text!r} must be LON,LAT in degrees (e.g. 32,-69), latitude -90..90"
        )
    lon %= 360.0
    return LonLatBox(lon, lon, lat, lat)


@dataclass
class PairColumns:
    """Columns of the pair table at one version, in id order: floats (NULL as NaN),
    booleans, or integer codes of strings in lexicographic order (``codes`` maps a
    string column's values to their codes)."""

    version: int
    values: dict[str, np.ndarray] = field(default_factory=dict)
    codes: dict[str, dict[str, int]] = field(default_factory=dict)

    def load(self, session: Session, names: set[str]) -> None:
        """Read the columns ``names`` (with the ids) not held yet."""
        missing = sorted({"id", *names} - set(self.values))
        if not missing:
            return
        statement = select(*(getattr(Pair, n) for n in missing)).order_by(Pair.id)
        connection = session.connection()
        rows = connection.exec_driver_sql(str(statement.compile(dialect=connection.dialect)))
        columns = list(zip(*rows.all())) or [()] * len(missing)
        for name, column in zip(missing, columns):
            if name in _STRINGS:
                vocabulary, codes = np.unique(np.array(column, dtype=str), return_inverse=True)
                self.values[name] = codes.reshape(-1)
                self.codes[name] = {text: code for code, text in enumerate(vocabulary.tolist())}
            else:
                self.values[name] = np.array(column, dtype=float)

    def select(self, query: Any, box: LonLatBox | None) -> tuple[int, np.ndarray]:
        """Total number of pairs matching ``query`` (a ``PairQuery``; its bbox parsed as
        ``box``) and the ids of its page, in order (ties by id)."""
        matching = np.flatnonzero(self._mask(query, box))
        total = len(matching)
        key = self.values[query.sort.lstrip("-")][matching]
        descending = query.sort.startswith("-")
        key = np.where(
            np.isnan(key), np.inf if descending else -np.inf, -key if descending else key
        )  # NULLs first ascending, last descending
        end = query.offset + query.limit
        if end < len(key):  # only the rows up to the page's end need sorting
            bound = np.partition(key, end - 1)[end - 1]
            matching, key = matching[key <= bound], key[key <= bound]
        ids = self.values["id"][matching]
        page = np.lexsort((ids, key))[query.offset : end]
        return total, ids[page].astype(int)

    def _mask(self, query: Any, box: LonLatBox | None) -> np.ndarray:
        v, codes = self.values, self.codes
        keep = np.ones(len(v["id"]), bool)
        if query.status != "all":
            keep &= (v["candidate"] == 1) == (query.status == "candidate")
        if query.recommended is not None:
            keep &= (v["recommended"] == 1) == query.recommended
        if query.geometry_source is not None:
            keep &= v["geometry_source"] == codes["geometry_source"].get(query.geometry_source, -1)
        if query.product is not None:
            keep &= (v["left_id"] == codes["left_id"].get(query.product, -1)) | (
                v["right_id"] == codes["right_id"].get(query.product, -1)
            )
        for wanted in (box, None if query.site is None else site_box(query.site)):
            if wanted is not None:
                keep &= boxes_overlap(
                    v["lon_min"], v["lon_max"], v["lat_min"], v["lat_max"], wanted
                )
        with np.errstate(invalid="ignore"):  # NaN (NULL) never passes a bound
            for name, low, high in _bounds(query):
                if low is not None:
                    keep &= v[name] >= low
                if high is not None:
                    keep &= v[name] <= high
        return keep


def _bounds(query: Any) -> list[tuple[str, float | None, float | None]]:
    """The (column, min, max) filters a query sets."""
    bounds = [
        (name, getattr(query, f"{name}_min"), getattr(query, f"{name}_max"))
        for name in NUMERIC_COLUMNS
    ]
    return [(name, low, high) for name, low, high in bounds if (low, high) != (None, None)]


def _used_columns(query: Any, box: LonLatBox | None) -> set[str]:
    """The columns a query filters or sorts on."""
    used = {query.sort.lstrip("-"), *(name for name, _, _ in _bounds(query))}
    used |= {"candidate"} if query.status != "all" else set()
    used |= {"recommended"} if query.recommended is not None else set()
    used |= {"geometry_source"} if query.geometry_source is not None else set()
    used |= {"left_id", "right_id"} if query.product is not None else set()
    located = box is not None or query.site is not None
    return used | (set(_BOX) if located else set())


def boxes_overlap(
    lon_min: np.ndarray,
    lon_max: np.ndarray,
    lat_min: np.ndarray,
    lat_max: np.ndarray,
    box: LonLatBox,
) -> np.ndarray:
    """Whether stored boxes (arrays, degrees) overlap ``box``, both under the seam rule
    (``server.core.models.bbox_overlaps`` on arrays; NaN boxes never match)."""
    with np.errstate(invalid="ignore"):
        wraps = lon_min > lon_max
        if box.crosses_seam:
            lon_ok = wraps | (lon_max >= box.lon_min) | (lon_min <= box.lon_max)
        else:
            inside = (lon_min <= box.lon_max) & (lon_max >= box.lon_min)
            lon_ok = np.where(wraps, (lon_min <= box.lon_max) | (lon_max >= box.lon_min), inside)
        lat_ok = (lat_min <= box.lat_max) & (lat_max >= box.lat_min)
    return ~np.isnan(lon_min) & lon_ok & lat_ok


_cache: dict[str, PairColumns] = {}
_lock = threading.Lock()


def pair_columns(session: Session, names: set[str]) -> PairColumns:
    """Columns ``names`` of the session's pair table at its current version. A column is
    read once per version; the version is read again after loading, and the load redone
    if the table changed meanwhile (the reads need not share one transaction)."""
    key = str(session.get_bind().engine.url)
    with _lock:
        for _ in range(_LOAD_ATTEMPTS):
            version = table_version(session)
            cached = _cache.get(key)
            if cached is None or cached.version != version:
                cached = PairColumns(version)
            cached.load(session, names)
            if table_version(session) == version:
                _cache[key] = cached
                return cached
    raise RuntimeError("the pair table kept changing while its columns were read: retry")


def page_of_pairs(session: Session, query: Any, box: LonLatBox | None) -> tuple[int, list[Row]]:
    """Total and page rows (in order; every pairs column, by attribute) of the pairs
    matching ``query`` (a ``PairQuery``) and ``box``."""
    total, ids = pair_columns(session, _used_columns(query, box)).select(query, box)
    table = Pair.__table__
    found = session.execute(select(table).where(table.c.id.in_(ids.tolist())))
    rows = {row.id: row for row in found}
    return total, [rows[i] for i in ids.tolist()]
