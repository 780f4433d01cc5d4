"""The FastAPI application factory."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from app import __version__
from app.data.db import make_engine, upgrade
from app.live.clock import Clock
from app.live.manager import LiveManager
from app.web import errors, study
from app.web.config import Settings
from app.web.routes import api, pages, ws
from app.web.templating import STATIC_DIR

log = logging.getLogger(__name__)


def create_app(settings: Settings | None = None, *, clock: Clock | None = None) -> FastAPI:
    """The app; its lifespan migrates the database, recovers trials, runs the tick clocks.

    ``clock`` is where the live server reads time and waits (default: the wall clock).
    """
    settings = study.apply_protocol(settings or Settings())

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if settings.migrate_on_start:
            upgrade(settings.database_url)
        engine = make_engine(settings.database_url, sqlite_synchronous=settings.sqlite_synchronous)
        manager = LiveManager(
            engine=engine,
            live=settings.live,
            sqlite_synchronous=settings.sqlite_synchronous,
            clock=clock,
        )
        app.state.live = manager
        await manager.start()
        try:
            yield
        finally:
            await manager.stop()
            engine.dispose()

    app = FastAPI(title="SARTrust", version=__version__, lifespan=lifespan)
    app.state.settings = settings
    app.include_router(pages.router)
    app.include_router(api.router)
    app.include_router(ws.router)
    study.install(app)
    errors.install(app)
    app.mount("/static", StaticFiles(directory=str(STATIC_DIR), check_dir=False), name="static")
    return app


__all__ = ["create_app"]
