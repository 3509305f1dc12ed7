"""The catalog's stereo pair table: built in one pass, updated per ingested product,
rescored when the criteria change. A pair keeps its id (its two products) through every
recomputation, and an id is never given to another pair.

A product is compared with its spatial neighbours only: for the incremental update, the
products whose stored boxes overlap its box (``bbox_overlaps``, seam and poles handled);
for the full build, the KD-tree of ``pipeline.pairs.find_pairs``. Both keep a pair only
when the footprints overlap with a positive area, so they give the same table. Rows hold
the figures and the verdict (score, candidate, recommended); the explanation and the
common footprint polygon are derived from them when asked for.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, fields
from typing import cast

import numpy as np
from sqlalchemy import (
    Float,
    Table,
    and_,
    bindparam,
    case,
    delete,
    func,
    insert,
    or_,
    select,
    true,
    update,
)
from sqlalchemy.engine import Connection, Dialect, Row
from sqlalchemy.orm import Session
from sqlalchemy.sql.elements import ColumnElement

from pipeline.camera import LinescanCamera, load_isd
from pipeline.errors import CameraError
from pipeline.geometry.geodesy import LonLatBox
from pipeline.pairs import (
    PairCriteria,
    PairTable,
    View,
    common_footprint,
    find_pairs,
    pairs_of,
    score_columns,
)
from pipeline.pairs.footprints import corners_from_geojson
from pipeline.pairs.geometry import nullable_list
from pipeline.pairs.scoring import SCORED_FIELDS
from server.core.models import Camera, Pair, PairState, Product, bbox_overlaps, utc_now

log = logging.getLogger(__name__)

STATE_ROW_ID = 1
_VIEW_FIELDS = tuple(
    f.name for f in fields(View) if f.name not in {"product_id", "corners", "camera"}
)
"""View fields read from the products row under the same name."""
_VIEW_COLUMNS = (
    Product.id,
    Product.footprint_geojson,
    *(getattr(Product, name) for name in _VIEW_FIELDS),
    Camera.status.label("camera_status"),
    Camera.isd_path,
)
_FLOAT_COLUMNS = frozenset(c.name for c in Pair.__table__.columns if isinstance(c.type, Float))
_VERDICT = ("score", "candidate", "recommended")
"""The columns that depend on the criteria."""


def load_criteria(session: Session) -> PairCriteria:
    """The criteria in force: the stored ones, else the defaults."""
    state = session.get(PairState, STATE_ROW_ID)
    return PairCriteria.from_dict(state.criteria) if state and state.criteria else PairCriteria()


def table_version(session: Session) -> int:
    """The pair table's version (0 before its first change)."""
    version = session.scalar(select(PairState.version).where(PairState.id == STATE_ROW_ID))
    return version or 0


def _changed(session: Session, criteria: PairCriteria | None = None) -> None:
    """Bump the pair table's version (and store new criteria), in the session's transaction."""
    state = session.get(PairState, STATE_ROW_ID) or PairState(id=STATE_ROW_ID, version=0)
    state.version += 1
    if criteria is not None:
        state.criteria = criteria.as_dict()
    state.updated_at = utc_now()
    session.add(state)


def views_where(
    session: Session, condition: ColumnElement[bool], with_camera: bool = True
) -> dict[str, View]:
    """The products matching ``condition`` that have a footprint, as pair geometry sees
    them, by id; each with its camera when ``with_camera`` and its ISD is valid and loads."""
    statement = (
        select(*_VIEW_COLUMNS)
        .outerjoin(Camera)
        .where(Product.footprint_geojson.is_not(None), condition)
    )
    views = {}
    for row in session.execute(statement).mappings():
        camera = _camera(row["id"], row["camera_status"], row["isd_path"]) if with_camera else None
        views[row["id"]] = View(
            product_id=row["id"],
            camera=camera,
            corners=corners_from_geojson(row["footprint_geojson"]),
            **{name: row[name] for name in _VIEW_FIELDS},
        )
    return views


def _camera(product_id: str, status: str | None, isd_path: str | None) -> LinescanCamera | None:
    if status != "ok" or isd_path is None:
        return None
    try:
        return LinescanCamera(load_isd(isd_path))
    except CameraError as exc:  # changed on disk since ingest: label-only geometry
        log.warning("pairs of %s use label-only geometry: %s", product_id, exc)
        return None


def _insert(
    session: Session, table: PairTable, criteria: PairCriteria, ids: dict[tuple[str, str], int]
) -> int:
    """Insert the pairs of ``table``, scored under ``criteria``, a pair listed in ``ids``
    (by left and right product) under its former id; return how many."""
    if not len(table):
        return 0
    columns = table.columns | score_columns(table.columns, criteria)
    lists = {name: nullable_list(values) for name, values in columns.items()}
    lists["computed_at"] = [utc_now()] * len(table)
    former = [ids.get(key) for key in zip(lists["left_id"], lists["right_id"])]
    for keep in (True, False):  # rows keeping their id, then new rows (ids from the table)
        rows = [k for k, pair_id in enumerate(former) if (pair_id is not None) == keep]
        if rows:
            part = {name: [values[k] for k in rows] for name, values in lists.items()}
            part |= {"id": [former[k] for k in rows]} if keep else {}
            _execute_many(session.connection(), part)
    return len(table)


def _pair_ids(session: Session, condition: ColumnElement[bool]) -> dict[tuple[str, str], int]:
    """Ids of the stored pairs matching ``condition``, by left and right product."""
    rows = session.execute(select(Pair.left_id, Pair.right_id, Pair.id).where(condition))
    return {(left, right): pair_id for left, right, pair_id in rows}


def _execute_many(
    connection: Connection,
    lists: dict[str, list],
    statement: tuple[str, tuple[str, ...], bool] | None = None,
) -> None:
    """Run an insert of pairs rows (or ``statement``, from ``_rescore_statement``) for
    parameters given as column lists, through the driver's executemany with values
    converted by each column type's bind processor: at 1e5 rows SQLAlchemy's per-row
    parameter handling would cost several times the database's own work."""
    sql, order, positional = statement or _insert_statement(connection.dialect, tuple(lists))
    rows = list(zip(*(_bound(name, lists[name], connection.dialect) for name in order)))
    connection.exec_driver_sql(sql, rows if positional else [dict(zip(order, r)) for r in rows])


@functools.lru_cache(maxsize=8)
def _insert_statement(
    dialect: Dialect, names: tuple[str, ...]
) -> tuple[str, tuple[str, ...], bool]:
    """SQL of an insert of these pairs columns, its parameter order and paramstyle kind."""
    compiled = insert(Pair).compile(dialect=dialect, column_keys=list(names))
    return str(compiled), tuple(compiled.positiontup or names), compiled.positional


@functools.lru_cache(maxsize=8)
def _rescore_statement(dialect: Dialect) -> tuple[str, tuple[str, ...], bool]:
    """SQL of an update of one pair's verdict by id (parameter ``pair_id``), as above."""
    table = cast(Table, Pair.__table__)  # declared as a FromClause; a Table for a model
    compiled = (
        update(table)
        .where(table.c.id == bindparam("pair_id"))
        .values({name: bindparam(name) for name in _VERDICT})
    ).compile(dialect=dialect)
    return str(compiled), tuple(compiled.positiontup or ("pair_id", *_VERDICT)), compiled.positional


def _bound(name: str, values: list, dialect: Dialect) -> list:
    """Values of column ``name`` as the driver takes them (floats are floats already)."""
    column = Pair.__table__.c.get(name)
    bind = None if column is None else column.type.bind_processor(dialect)
    if bind is None or name in _FLOAT_COLUMNS:
        return values
    converted: dict = {}  # few distinct values: booleans, one timestamp, two sources
    return [converted[v] if v in converted else converted.setdefault(v, bind(v)) for v in values]


def update_pairs_for(session: Session, product: Product) -> int:
    """Recompute the pairs of one product (just added or changed) with its neighbours, in
    the session's transaction; return how many it has."""
    session.flush()
    involved = or_(Pair.left_id == product.id, Pair.right_id == product.id)
    ids = _pair_ids(session, involved)
    session.execute(delete(Pair).where(involved))
    _changed(session)
    view = views_where(session, Product.id == product.id).get(product.id)
    box = product.bbox()
    if view is None or box is None:
        return 0
    neighbours = views_where(
        session,
        and_(_selective_latitude(box), bbox_overlaps(Product, box), Product.id != product.id),
    )
    return _insert(session, pairs_of(view, list(neighbours.values())), load_criteria(session), ids)


def _selective_latitude(box: LonLatBox) -> ColumnElement[bool]:
    """An always-true bound that steers SQLite's planner (no range statistics) to the
    latitude index that selects few rows near ``box``: the bound on lat_min in the south,
    where lat_max >= box.lat_min holds for every product near the pole, lat_max in the
    north. With two bounds on one column it estimates that column the more selective."""
    if box.lat_min + box.lat_max < 0:
        return Product.lat_min >= -90.0
    return Product.lat_max <= 90.0


def rebuild_pairs(session: Session) -> int:
    """Recompute the whole pair table from the catalogued products (one transaction)."""
    table = find_pairs(list(views_where(session, true()).values()))
    ids = _pair_ids(session, true())
    session.execute(delete(Pair))
    count = _insert(session, table, load_criteria(session), ids)
    _changed(session)
    session.commit()
    return count


def save_criteria(session: Session, criteria: PairCriteria) -> int:
    """Store new criteria and rescore every pair under them; return the pairs rescored."""
    _changed(session, criteria)
    names = ("id", *SCORED_FIELDS)
    rows = session.execute(select(*(getattr(Pair, name) for name in names))).all()
    if rows:
        columns = {
            name: np.array(values, dtype=object if name == "geometry_source" else float)
            for name, values in zip(names, zip(*rows))
        }
        verdict = score_columns(columns, criteria)
        lists = {"pair_id": [int(i) for i in columns["id"]]}
        lists |= {name: verdict[name].tolist() for name in _VERDICT}
        connection = session.connection()
        _execute_many(connection, lists, _rescore_statement(connection.dialect))
    session.commit()
    return len(rows)


def common_footprint_geojson(session: Session, pair: Pair | Row) -> dict | None:
    """The pair's common footprint as a GeoJSON Polygon (lon, lat degrees), from its two
    products' footprints; None if they no longer overlap."""
    ids = (pair.left_id, pair.right_id)
    views = views_where(session, Product.id.in_(ids), with_camera=False)
    return common_footprint(*(views[i] for i in ids)) if len(views) == 2 else None


@dataclass(frozen=True)
class PairCounts:
    """Pairs in the table, candidates among them, recommended among those."""

    pairs: int
    candidates: int
    recommended: int


def count_pairs(session: Session) -> PairCounts:
    """The counts of the pair table."""
    total, candidates, recommended = session.execute(
        select(
            func.count(),
            func.coalesce(func.sum(case((Pair.candidate, 1), else_=0)), 0),
            func.coalesce(func.sum(case((Pair.recommended, 1), else_=0)), 0),
        )
    ).one()
    return PairCounts(total, candidates, recommended)
