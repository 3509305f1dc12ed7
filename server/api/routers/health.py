"""Liveness check: the application answers; the catalog's size and reachability, read
without the request pool (``server.api.monitor``)."""

from __future__ import annotations

from importlib.metadata import version

from fastapi import APIRouter, Request

from server.api.schemas import HealthOut

router = APIRouter(prefix="/health", tags=["health"])
VERSION = version("ohrc-dem-studio")


@router.get("", response_model=HealthOut)
async def health(request: Request) -> HealthOut:
    """ "ok", the application version, the number of catalogued products (read at most every
    2 s, on a connection of its own) and whether the database answered ("ok"), answered
    late ("slow": the last count is given) or failed ("unavailable"). Served from the
    event loop: no request thread, no connection of the request pool."""
    products, database = await request.app.state.health.check()
    return HealthOut(status="ok", version=VERSION, products=products, database=database)
