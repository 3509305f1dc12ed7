"""Values derived from the pair table, kept per table version.

A pair's verdict under the criteria (``pipeline.pairs.scoring.explain``) and its common
footprint (clipped from its products' footprints) follow from the pair table and the
products at one version of the table (``server.catalog.pairs.table_version``: bumped by
every product written, every rebuild and every change of criteria), yet computing them
took most of a pair listing's or a pair page's time (0.3 ms a verdict, 4 ms a footprint).
They are kept here by (database, version, pair id) and computed once per version; entries
of older versions are never asked for again and fall out as the least recently used.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

from sqlalchemy.orm import Session

from server.catalog.pairs import table_version

T = TypeVar("T")
KEPT_ENTRIES = 20_000
"""Entries kept per kind of value: a listing page of 1000 pairs and every pair page seen."""


def version_key(session: Session) -> tuple[str, int]:
    """The session's database and its pair table's version, naming what is kept."""
    return str(session.get_bind().engine.url), table_version(session)


class VersionMemo(Generic[T]):
    """A bounded, thread-safe map of (database, version, key) to a value computed once."""

    def __init__(self, size: int = KEPT_ENTRIES) -> None:
        self.size = size
        self._values: OrderedDict[tuple, T] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, version: tuple[str, int], key: Hashable, compute: Callable[[], T]) -> T:
        """The value of ``key`` at ``version`` (``version_key``), computed by ``compute``
        when not kept (outside the lock: two threads may both compute it, alike)."""
        name = (*version, key)
        with self._lock:
            if name in self._values:
                self._values.move_to_end(name)
                return self._values[name]
        value = compute()
        with self._lock:
            self._values[name] = value
            while len(self._values) > self.size:
                self._values.popitem(last=False)
        return value
