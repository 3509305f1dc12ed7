"""The FastAPI application: catalog REST API under /api, OpenAPI docs at /docs, web UI at /."""
from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from importlib.metadata import version
from pathlib import Path

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from server.db import make_engine, make_sessionmaker, upgrade_to_head
from server.jobs.worker import app_worker
from server.routers import dtms, health, ingest, pairs, products
from server.routers import jobs
from server.settings import Settings

WEB_DIR = Path(__file__).resolve().parents[1] / "web"


def create_app(settings: Settings | None = None, *, worker: bool = False) -> FastAPI:
    """Build the application: create the data directory, migrate the database to head,
    mount the routers and the static web files; with ``worker``, run an embedded job
    worker while the application runs."""
    settings = settings or Settings.from_env()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        with app_worker(app, worker):
            yield
        engine.dispose()

    app = FastAPI(title="OHRC DEM Studio", version=version("ohrc-dem-studio"),
                  docs_url="/docs", lifespan=lifespan)
    app.state.settings = settings
    app.state.sessionmaker = make_sessionmaker(engine)
    for module in (health, products, ingest, dtms, pairs):
        app.include_router(module.router)
    app.include_router(jobs.router)
    app.mount("/", StaticFiles(directory=WEB_DIR, html=True), name="web")
    return app
