"""The FastAPI application: catalog REST API under /api, OpenAPI docs at /docs, web UI at /."""

from __future__ import annotations

import asyncio
import contextlib
import os
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from importlib.metadata import version
from pathlib import Path

from fastapi import APIRouter, FastAPI
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles
from starlette.types import Scope

from server.api.auth import install_access, reload_tokens_on_hangup
from server.api.errors import install_error_answers
from server.api.monitor import CatalogHealth
from server.api.routers import (
    dems,
    dtms,
    estimate,
    footprints,
    health,
    heights,
    ingest,
    jobs,
    mosaics,
    pairs,
    products,
    rois,
    stages,
    tiles,
)
from server.core.admission import install_admission, set_request_threads
from server.core.db import make_engine, make_sessionmaker, upgrade_to_head
from server.core.limits import install_limits
from server.core.settings import Settings
from server.jobs.broadcast import JobChanges
from server.jobs.worker import app_worker

WEB_DIR = Path(__file__).resolve().parents[2] / "web" / "dist"
"""The built front end (``npm run build`` in web/)."""
NOT_BUILT_PAGE = """<!doctype html><html lang="en"><meta charset="utf-8">
<title>OHRC DEM Studio</title><h1>OHRC DEM Studio: the web front end is not built</h1>
<p>Build it with <code>make demo</code>, or
<code>cd web &amp;&amp; npm ci &amp;&amp; npm run build</code>, then reload this page.
The API works meanwhile: <a href="/docs">/docs</a>.</p></html>"""


class WebFiles(StaticFiles):
    """The built front end; while web/dist has no index.html, every page is a 503 that says
    how to build it (the API and /docs keep working)."""

    async def check_config(self) -> None:
        if Path(str(self.directory)).is_dir():
            await super().check_config()

    async def get_response(self, path: str, scope: Scope):
        if not (Path(str(self.directory)) / "index.html").is_file():
            return HTMLResponse(NOT_BUILT_PAGE, status_code=503)
        return await super().get_response(path, scope)


def api_router() -> APIRouter:
    """Every router of the API under one ``/api`` router, in the order their paths are
    matched (estimate's ``/jobs/estimate`` before jobs' ``/jobs/{job_id}``)."""
    api = APIRouter(prefix="/api")
    for module in (
        health,
        products,
        ingest,
        dtms,
        pairs,
        tiles,
        footprints,
        rois,
        estimate,
        jobs,
        stages,
        mosaics,
        dems,
        heights,
    ):
        api.include_router(module.router)
    return api


def create_app(
    settings: Settings | None = None, *, worker: bool = False, reload_tokens: bool = False
) -> FastAPI:
    """Build the application: create the data directory, migrate the database to head,
    mount the routers and the static web files; with ``worker``, run an embedded job
    worker while the application runs; with ``reload_tokens`` (``ohrc serve``), SIGHUP
    re-reads the access tokens from the environment and the token file."""
    settings = settings or Settings.from_env()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    upgrade_to_head(settings.database_url)
    service = settings.service
    engine = make_engine(
        settings.database_url, pool_size=service.pool_size, pool_timeout_s=service.db_pool_timeout_s
    )

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        set_request_threads(service)
        if reload_tokens and app.state.access.enabled:
            reload_tokens_on_hangup(app.state.access, os.environ)
        reader = asyncio.create_task(app.state.job_changes.run(), name="ohrc-job-changes")
        try:
            with app_worker(app, worker):
                yield
        finally:
            reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await reader
            app.state.job_changes.close()
            app.state.health.close()
            engine.dispose()

    app = FastAPI(
        title="OHRC DEM Studio",
        version=version("ohrc-dem-studio"),
        docs_url="/docs",
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.job_changes = JobChanges(settings.database_url)  # read by a lifespan task
    app.state.health = CatalogHealth(settings.database_url)
    app.state.sessionmaker = make_sessionmaker(engine)
    app.include_router(api_router())
    install_admission(app, service)  # before the access check: inside it
    install_limits(app)  # before the access check: its middleware runs inside the check's
    install_access(
        app,
        settings.api_tokens,
        settings.cors_origins,  # before the "/" mount
        settings.session_max_age_s,
    )
    install_error_answers(app)
    app.mount("/", WebFiles(directory=WEB_DIR, html=True, check_dir=False), name="web")
    return app
