"""The FastAPI application factory."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from app import __version__
from app.console.data_jobs import DataJobs
from app.console.registry import StudyRegistry
from app.data.db import NotWritable, check_writable, make_engine, upgrade
from app.live.hosting.leases import HostingError
from app.live.manager import LiveManager
from app.live.rooms.clock import Clock
from app.study.controller import study_controllers
from app.study.protocol.loader import MAX_PROTOCOL_BYTES
from app.web import auth, errors, study
from app.web.config import Settings
from app.web.headers import SecurityHeaders
from app.web.limits import BodyLimitMiddleware, RateLimiter
from app.web.prometheus import Metrics
from app.web.routes import api, console, console_data, docs, login, pages, prometheus, ws
from app.web.templating import STATIC_DIR

log = logging.getLogger(__name__)

#: the protocol upload's body limit: the largest protocol and room for its multipart form
UPLOAD_BODY_BYTES = MAX_PROTOCOL_BYTES + 16_384


def create_app(settings: Settings | None = None, *, clock: Clock | None = None) -> FastAPI:
    """The app; its lifespan migrates the database, recovers trials, runs the tick clocks.

    ``clock`` is where the live server reads time and waits (default: the wall clock).
    """
    settings = study.apply_protocol(settings or Settings())

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        engine = make_engine(settings.database_url, sqlite_synchronous=settings.sqlite_synchronous)
        try:
            check_writable(engine)
        except NotWritable as exc:  # one clear line, not a traceback
            engine.dispose()
            raise SystemExit(
                f"sartrust serve: the database {engine.url.render_as_string()} cannot be "
                f"written ({exc}); check that its file and folder are writable and the disk "
                "has space"
            ) from None
        if settings.migrate_on_start:
            upgrade(settings.database_url)
        manager = LiveManager(
            engine=engine,
            live=settings.live,
            sqlite_synchronous=settings.sqlite_synchronous,
            clock=clock,
            hosting=settings.hosting,
            port=settings.port,
            controllers=study_controllers(),
        )
        app.state.live = manager
        try:
            await manager.start()
        except HostingError as exc:
            raise SystemExit(f"sartrust serve: {exc}") from None
        app.state.metrics = _metrics(manager, settings)
        app.state.studies = await StudyRegistry.load(manager, settings.protocol)
        app.state.data_jobs = DataJobs(engine, lambda: list(app.state.studies.records.values()))
        _offer_setup(app, manager, settings)
        try:
            yield
        finally:
            hub = getattr(app.state, "monitor_hub", None)
            if hub is not None:  # the console's monitor streams
                await hub.stop()
            await asyncio.to_thread(app.state.data_jobs.close)  # a running export ends first
            await app.state.studies.stop()
            app.state.metrics.stop()
            await manager.stop()
            app.state.auth.close()
            engine.dispose()

    # the schema and its page are served by routes/docs.py, behind login
    app = FastAPI(
        title="SARTrust",
        version=__version__,
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
        openapi_url=None,
    )
    app.state.settings = settings
    app.state.limiter = RateLimiter(settings.limits)
    app.add_middleware(SecurityHeaders)
    app.add_middleware(
        BodyLimitMiddleware,
        max_bytes=settings.limits.max_body_bytes,
        # the console's protocol upload: the largest protocol file and its form around it
        larger={"/console/studies": max(settings.limits.max_body_bytes, UPLOAD_BODY_BYTES)},
    )
    auth.install(app, settings)
    app.include_router(login.router)
    app.include_router(console.router)
    app.include_router(console_data.router)
    app.include_router(docs.router)
    app.include_router(pages.router)
    app.include_router(api.router)
    app.include_router(ws.router)
    app.include_router(prometheus.router)
    study.install(app)
    errors.install(app)
    app.mount("/static", StaticFiles(directory=str(STATIC_DIR), check_dir=False), name="static")
    return app


def _metrics(manager: LiveManager, settings: Settings) -> Metrics:
    """The Prometheus registry of this process, on its own address when one is set."""
    info = {"hosting": str(settings.hosting.mode), "worker": manager.worker}
    metrics = Metrics(manager, info)
    metrics.install()
    address = settings.prometheus.address()
    if address is not None:
        try:
            metrics.listen(*address)
        except OSError as exc:
            metrics.stop()
            raise SystemExit(
                f"sartrust serve: cannot serve the metrics on {settings.prometheus.listen} "
                f"({exc.strerror or exc}); choose a free SARTRUST_PROMETHEUS__LISTEN"
            ) from None
        log.info("Prometheus metrics on http://%s:%d/metrics", *address)
    return metrics


def _offer_setup(app: FastAPI, manager: LiveManager, settings: Settings) -> None:
    """With no experimenter account yet, print a one-time link that creates the first one."""
    from app.console.accounts import count_accounts

    with manager.sessions() as s:
        if count_accounts(s):
            return
    if settings.hosting.shared:  # a one-time link would work on this worker only
        print(
            "\nNo experimenter account yet. With several workers, create the first one with\n"
            "    sartrust admin --db DATABASE_URL add EMAIL\n",
            flush=True,
        )
        return
    token = app.state.auth.new_setup_token()
    base = (settings.public_url or "").rstrip("/")
    print(
        f"\nNo experimenter account yet. Create the first one (this link works once):\n"
        f"    {base}/setup?token={token}\n",
        flush=True,
    )


__all__ = ["create_app"]
