"""``sartrust serve`` and ``sartrust db upgrade``.

Heavy imports (FastAPI, uvicorn, SQLAlchemy) happen inside :func:`run`.
"""

from __future__ import annotations

import argparse
import contextlib
import sys


def build_parser(command: str) -> argparse.ArgumentParser:
    if command == "serve":
        parser = argparse.ArgumentParser(
            prog="sartrust serve", description="run the study server (FastAPI on uvicorn)"
        )
        parser.add_argument("--host", default="127.0.0.1", help="interface (default 127.0.0.1)")
        parser.add_argument("--port", type=int, default=8000, help="port (default 8000)")
        parser.add_argument(
            "--db", default=None, help="SQLAlchemy URL (default: sqlite:///./sartrust.sqlite)"
        )
        parser.add_argument("--protocol", default=None, help="study protocol file")
        parser.add_argument(
            "--time-scale",
            type=float,
            default=None,
            help="game seconds per wall second (default 1; larger for bots and tests)",
        )
        parser.add_argument(
            "--restart-policy",
            choices=("resume", "replace"),
            default=None,
            help="what happens to running trials after a restart (default resume)",
        )
        parser.add_argument(
            "--pause-limit", type=float, default=None, help="seconds a trial may stay paused"
        )
        parser.add_argument("--log-level", default="info", help="uvicorn log level")
        parser.add_argument(
            "--forwarded-allow-ips",
            default=None,
            metavar="ADDRESSES",
            help="believe X-Forwarded-For/-Proto only from these reverse proxies (comma-"
            "separated addresses or networks, e.g. 127.0.0.1 for a proxy on this machine); "
            "default: from nobody (SARTRUST_FORWARDED_ALLOW_IPS)",
        )
        parser.add_argument(
            "--workers",
            type=int,
            default=1,
            help="worker processes on ports PORT, PORT+1, ... sharing one PostgreSQL database "
            "(put the proxy of deploy/ in front; docs/deploy.md)",
        )
        parser.add_argument(
            "--hosting",
            choices=("single", "shared"),
            default=None,
            help="'shared': this process is one of several workers on one PostgreSQL database, "
            "each trial hosted by one of them under a lease (default single; --workers sets it)",
        )
        parser.add_argument(
            "--worker-name", default=None, help="this worker's unique name (default HOST:PORT)"
        )
        return parser
    if command == "db":
        parser = argparse.ArgumentParser(prog="sartrust db", description="database maintenance")
        sub = parser.add_subparsers(dest="action", required=True)
        up = sub.add_parser("upgrade", help="apply the migrations (create or update the schema)")
        up.add_argument("--db", default=None, help="SQLAlchemy URL (default: the server's)")
        up.add_argument("--revision", default="head", help="target revision (default head)")
        sub.add_parser("current", help="print the schema revision").add_argument("--db")
        return parser
    raise ValueError(f"app.live.cli does not serve command {command!r}")


def _settings(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from app.web.config import Settings

    settings = Settings()
    changes: dict = {}
    if getattr(args, "db", None):
        changes["database_url"] = args.db
    if getattr(args, "protocol", None):
        from pathlib import Path

        changes["protocol"] = Path(args.protocol)
    live: dict = {}
    if getattr(args, "time_scale", None) is not None:
        live["time_scale"] = args.time_scale
    if getattr(args, "restart_policy", None) is not None:
        live["restart_policy"] = args.restart_policy
    if getattr(args, "pause_limit", None) is not None:
        live["pause_limit"] = args.pause_limit
    if getattr(args, "port", None) is not None:
        changes["port"] = args.port
    if getattr(args, "forwarded_allow_ips", None) is not None:
        changes["forwarded_allow_ips"] = args.forwarded_allow_ips
    shared = getattr(args, "hosting", None) or getattr(args, "worker_name", None)
    if shared:
        given = settings.hosting.model_dump(exclude_unset=True)
        if args.hosting:
            given["mode"] = args.hosting
        if args.worker_name:
            given["worker_name"] = args.worker_name
        changes["hosting"] = type(settings.hosting).model_validate(given)
    if live:
        from app.live.settings import LiveSettings

        # only the fields actually given stay "set": a protocol fills in the others
        given = settings.live.model_dump(exclude_unset=True) | live
        changes["live"] = LiveSettings.model_validate(given)
    return settings.model_copy(update=changes)


def run(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    try:
        settings = _settings(args)
    except ValidationError as exc:
        print(f"sartrust {args.command}: {exc}", file=sys.stderr)
        return 2
    if args.command == "db":
        from app.data.db import current_revision, upgrade

        if args.action == "upgrade":
            upgrade(settings.database_url, args.revision)
            print(f"database at revision {current_revision(settings.database_url)}")
        else:
            print(current_revision(settings.database_url) or "(empty)")
        return 0

    if settings.protocol is not None and not settings.protocol.is_file():
        print(f"sartrust serve: protocol file {settings.protocol} not found", file=sys.stderr)
        return 2
    if args.workers < 1:
        print("sartrust serve: --workers must be at least 1", file=sys.stderr)
        return 2
    postgres = settings.database_url.startswith("postgresql")
    if (args.workers > 1 or settings.hosting.shared) and not postgres:
        print(
            "sartrust serve: several workers need a PostgreSQL database (--db "
            "postgresql+psycopg://USER@HOST/DB): SQLite serves one process. Leave out "
            "--workers (and --hosting shared) to run one process on SQLite.",
            file=sys.stderr,
        )
        return 2
    if args.workers > 1:
        from app.live.workers import run_workers

        return run_workers(args, settings)
    from app.data.db import NotWritable, check_writable, make_engine

    engine = make_engine(settings.database_url)
    try:  # refuse a read-only database or a full disk before anything starts
        check_writable(engine)
    except NotWritable as exc:
        print(
            f"sartrust serve: the database {engine.url.render_as_string()} cannot be written "
            f"({exc}); check that its file and folder are writable and the disk has space",
            file=sys.stderr,
        )
        return 2
    finally:
        engine.dispose()
    import uvicorn

    from app.live.readiness import NotifyingServer
    from app.web.config import InsecureConfiguration
    from app.web.main import create_app

    if settings.public_url is None:
        shown = "127.0.0.1" if args.host in ("0.0.0.0", "::", "") else args.host
        settings = settings.model_copy(update={"public_url": f"http://{shown}:{args.port}"})
    try:
        app = create_app(settings)
    except InsecureConfiguration as exc:
        print(f"sartrust serve: {exc}", file=sys.stderr)
        return 2
    # permessage-deflate costs more CPU per tick message than it saves on loopback or LAN
    config = uvicorn.Config(
        app,
        host=args.host,
        port=args.port,
        log_level=args.log_level,
        # forwarded headers only from the proxies named (uvicorn's own default believes
        # 127.0.0.1, so any local process could claim any address)
        proxy_headers=bool(settings.forwarded_allow_ips),
        forwarded_allow_ips=settings.forwarded_allow_ips or "",
        ws="auto",
        ws_per_message_deflate=False,
        # a websocket frame is read whole before the app sees it: keep it near the protocol's
        # 4096-character limit instead of uvicorn's 16 MiB
        ws_max_size=WS_MAX_BYTES,
    )
    server = NotifyingServer(config)  # uvicorn.run's server, telling NOTIFY_SOCKET it listens
    with contextlib.suppress(KeyboardInterrupt):
        server.run()
    return 0 if server.started else STARTUP_FAILURE


#: the exit status of a server that never started listening (uvicorn's)
STARTUP_FAILURE = 3
#: largest websocket message uvicorn reads (bytes): the protocol's limit in UTF-8, with room
WS_MAX_BYTES = 4 * 4096

__all__ = ["WS_MAX_BYTES", "build_parser", "run"]
