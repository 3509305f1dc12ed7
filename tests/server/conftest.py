"""Fixtures of the server tests: settings on a real SQLite file, sessions, the app, DTMs."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import rasterio
from affine import Affine
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from sqlalchemy.orm import Session

# The job tests' fixtures (both databases, the tiny archive catalogued):
from jobs_support import catalog, database_url, job_settings, tiny_archive  # noqa: F401
from server.api.app import create_app
from server.core.db import make_engine, make_sessionmaker, upgrade_to_head
from server.core.models import Base
from server.core.settings import Settings, sqlite_url

LUNAR_EQC = "+proj=eqc +R=1737400 +units=m +no_defs"
LUNAR_SOUTH_POLE = "+proj=stere +lat_0=-90 +lon_0=0 +k=1 +x_0=0 +y_0=0 +R=1737400 +units=m +no_defs"

WriteDtm = Callable[..., Path]


@pytest.fixture
def archive(tmp_path: Path) -> Path:
    """An empty archive root."""
    folder = tmp_path / "archive"
    folder.mkdir()
    return folder


@pytest.fixture
def settings(tmp_path: Path, archive: Path) -> Settings:
    """Settings with a data directory and an SQLite catalog file under tmp_path."""
    data_dir = tmp_path / "data"
    data_dir.mkdir()
    return Settings(
        data_dir=data_dir,
        database_url=sqlite_url(data_dir / "catalog.sqlite"),
        archive_roots=(archive,),
    )


@pytest.fixture
def session(settings: Settings) -> Iterator[Session]:
    """A session on the migrated catalog database."""
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    with make_sessionmaker(engine)() as db_session:
        yield db_session
    engine.dispose()


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    """A test client of the application on the settings' catalog."""
    with TestClient(create_app(settings)) as test_client:
        yield test_client


def row_counts(session: Session) -> dict[str, int]:
    """Number of rows per catalog table."""
    return {
        name: session.scalar(select(func.count()).select_from(table))
        for name, table in Base.metadata.tables.items()
    }


@pytest.fixture
def write_dtm() -> WriteDtm:
    """Write a float32 GeoTIFF DTM: ``write(path, crs=LUNAR_EQC, origin=(x, y), size=(w, h),
    pixel=5.0, nodata_rows=0)``; the first ``nodata_rows`` rows hold the no-data value."""

    def write(
        path: Path,
        crs: str | None = LUNAR_EQC,
        origin: tuple[float, float] = (0.0, 0.0),
        size: tuple[int, int] = (64, 48),
        pixel: float = 5.0,
        nodata_rows: int = 0,
    ) -> Path:
        width, height = size
        heights = np.linspace(-500.0, 500.0, width * height, dtype=np.float32)
        heights = heights.reshape(height, width)
        heights[:nodata_rows] = -32768.0
        transform = Affine(pixel, 0.0, origin[0], 0.0, -pixel, origin[1])
        profile = dict(
            driver="GTiff",
            width=width,
            height=height,
            count=1,
            dtype="float32",
            nodata=-32768.0,
            transform=transform,
            tiled=True,
            blockxsize=16,
            blockysize=16,
        )
        if crs is not None:
            profile["crs"] = crs
        path.parent.mkdir(parents=True, exist_ok=True)
        with rasterio.open(path, "w", **profile) as ds:
            ds.write(heights, 1)
        return path

    return write
