"""What ``GET /api/health`` reports, read without the request pool.

The health check answers from the event loop, never waiting for a request thread or a
connection of the request pool (a saturated API still answers it). The number of
catalogued products is read on a connection of its own, at most every ``MAX_AGE_S`` (or at
once after an ingest), and waited for at most ``WAIT_S``: a database that does not answer
in time makes the health ``database`` "slow" (the last count is given), one that fails
"unavailable". The answer never says more about the database than that.
"""

from __future__ import annotations

import asyncio
import logging
import time

import anyio
from sqlalchemy import func, select
from sqlalchemy.exc import SQLAlchemyError

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Product

log = logging.getLogger(__name__)

MAX_AGE_S = 2.0
WAIT_S = 0.5


class CatalogHealth:
    """The catalog's product count and reachability, for the health check."""

    def __init__(self, database_url: str) -> None:
        self._engine = make_engine(database_url, pool_size=1, pool_timeout_s=WAIT_S)
        self._sessions = make_sessionmaker(self._engine)
        self._limiter = anyio.CapacityLimiter(1)
        self.products = 0
        self.database = "unknown"
        self._read_at = -1e9
        self._reading: asyncio.Task | None = None

    def stale(self) -> None:
        """Read again at the next check (the catalog changed)."""
        self._read_at = -1e9

    async def check(self) -> tuple[int, str]:
        """(products, database state): "ok", "slow" or "unavailable"."""
        if time.monotonic() - self._read_at > MAX_AGE_S:
            if (
                self._reading is None
                or self._reading.done()
                or self._reading.get_loop() is not asyncio.get_running_loop()
            ):
                self._reading = asyncio.create_task(self._read())
            try:
                await asyncio.wait_for(asyncio.shield(self._reading), WAIT_S)
            except TimeoutError:
                self.database = "slow"
        return self.products, self.database

    async def _read(self) -> None:
        try:
            self.products = await anyio.to_thread.run_sync(self._count, limiter=self._limiter)
            self.database = "ok"
        except SQLAlchemyError as exc:
            log.warning("health check: the catalog cannot be read: %s", exc)
            self.database = "unavailable"
        self._read_at = time.monotonic()

    def _count(self) -> int:
        with self._sessions() as session:
            return session.scalar(select(func.count()).select_from(Product)) or 0

    def close(self) -> None:
        self._engine.dispose()
