"""Support of the pair page's API tests (tiles, geometry, ROIs): the application on an
SQLite catalog holding the tiny synthetic archive, ingested with browse pyramids.

The fixtures are named ``tiny_data_dir`` (once per module), ``tiny_settings``,
``tiny_catalog`` (a copy of it) and ``tiny_api``; a test module imports their functions
(``_tiny_api``...) so that pytest finds them."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.api.app import create_app
from server.catalog.browse import browse_folder
from server.catalog.ingest import ingest_paths
from server.core.db import make_engine, make_sessionmaker, upgrade_to_head
from server.core.models import Pair, Product
from server.core.settings import Settings, sqlite_url


@pytest.fixture(scope="module", name="tiny_data_dir")
def _tiny_data_dir(tmp_path_factory: pytest.TempPathFactory, tiny_archive: Path) -> Path:
    """A data directory whose catalog holds the tiny archive with its browse pyramids,
    built once per test module (tests get copies)."""
    data_dir = tmp_path_factory.mktemp("tiny_data") / "data"
    data_dir.mkdir()
    url = sqlite_url(data_dir / "catalog.sqlite")
    upgrade_to_head(url)
    engine = make_engine(url)
    with make_sessionmaker(engine)() as session:
        report = ingest_paths(
            session, [tiny_archive], [tiny_archive], browse_dir=browse_folder(data_dir)
        )
        assert not report.errors, report.errors
    engine.dispose()  # the last connection checkpoints the WAL into the file
    return data_dir


@pytest.fixture(name="tiny_settings")
def _tiny_settings(tmp_path: Path, archive: Path, tiny_archive: Path) -> Settings:
    """Settings on an empty data directory; archive roots: the (empty) test archive and the
    tiny archive."""
    data_dir = tmp_path / "data"
    data_dir.mkdir()
    return Settings(
        data_dir=data_dir,
        database_url=sqlite_url(data_dir / "catalog.sqlite"),
        archive_roots=(archive, tiny_archive),
    )


@pytest.fixture(name="tiny_catalog")
def _tiny_catalog(tiny_settings: Settings, tiny_data_dir: Path) -> Iterator[Session]:
    """A session on a copy of the catalog holding the tiny archive, with its pyramids."""
    shutil.copytree(tiny_data_dir, tiny_settings.data_dir, dirs_exist_ok=True)
    engine = make_engine(tiny_settings.database_url)
    with make_sessionmaker(engine)() as session:
        yield session
    engine.dispose()


@pytest.fixture(name="tiny_api")
def _tiny_api(tiny_settings: Settings, tiny_catalog: Session) -> Iterator[TestClient]:
    """The application on the catalogued tiny archive."""
    with TestClient(create_app(tiny_settings)) as client:
        yield client


def first_pair(session: Session) -> Pair:
    """The tiny archive's pair of highest score."""
    return session.scalars(select(Pair).order_by(Pair.score.desc(), Pair.id)).first()


def products_by_time(session: Session) -> list[Product]:
    """The catalogued products by acquisition time."""
    return list(session.scalars(select(Product).order_by(Product.start_utc)))


def decode_png(content: bytes) -> np.ndarray:
    """A PNG's pixels as stored: (rows, cols) grey or (rows, cols, 4) BGRA."""
    pixels = cv2.imdecode(np.frombuffer(content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert pixels is not None, "not a PNG"
    return pixels
