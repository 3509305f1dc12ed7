"""Liveness check: the application answers and its database is readable."""
from __future__ import annotations

from importlib.metadata import version

from fastapi import APIRouter
from sqlalchemy import func, select

from server.api.deps import SessionDep
from server.api.schemas import HealthOut
from server.core.models import Product

router = APIRouter(prefix="/health", tags=["health"])


@router.get("", response_model=HealthOut)
def health(session: SessionDep) -> HealthOut:
    """"ok", the application version and the number of catalogued products."""
    products = session.scalar(select(func.count()).select_from(Product)) or 0
    return HealthOut(status="ok", version=version("ohrc-dem-studio"), products=products)
