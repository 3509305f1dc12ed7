"""Liveness check: the application answers and its database is readable."""
from __future__ import annotations

from importlib.metadata import version

from fastapi import APIRouter
from sqlalchemy import func, select

from server.db import SessionDep
from server.models import Product
from server.schemas import HealthOut

router = APIRouter(prefix="/api/health", tags=["health"])


@router.get("", response_model=HealthOut)
def health(session: SessionDep) -> HealthOut:
    """"ok", the application version and the number of catalogued products."""
    products = session.scalar(select(func.count()).select_from(Product)) or 0
    return HealthOut(status="ok", version=version("ohrc-dem-studio"), products=products)
