"""``sartrust serve`` and ``sartrust db`` (upgrade, current, backup, restore).

Heavy imports (FastAPI, uvicorn, SQLAlchemy) happen inside :func:`run`.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import uvicorn

    from app.web.config import Settings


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
            "--log-format",
            choices=("text", "json"),
            default=None,
            help="log lines as text (default) or one JSON object per line (SARTRUST_LOG_FORMAT)",
        )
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
        b = sub.add_parser(
            "backup",
            help="a consistent copy of the database while the server runs (SQLite's online "
            "backup; pg_dump for PostgreSQL)",
        )
        b.add_argument("--db", default=None, help="SQLAlchemy URL (default: the server's)")
        b.add_argument("--out", required=True, help="the backup file to write (must not exist)")
        r = sub.add_parser("restore", help="restore a backup into a new, empty database")
        r.add_argument("--db", default=None, help="SQLAlchemy URL of the empty target database")
        r.add_argument("file", help="a file written by sartrust db backup")
        return parser
    raise ValueError(f"app.live.cli does not serve command {command!r}")


def _settings(args: argparse.Namespace) -> Settings:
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
    if getattr(args, "log_format", None) is not None:
        changes["log_format"] = args.log_format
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

        if args.action in ("backup", "restore"):
            return _backup_or_restore(args, settings.database_url)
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
        from app.live.hosting.workers import run_workers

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

    from app.live.hosting.readiness import NotifyingServer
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
    config = server_config(app, settings, args.host, args.port, args.log_level)
    server = NotifyingServer(config)  # uvicorn.run's server, telling NOTIFY_SOCKET it listens
    with contextlib.suppress(KeyboardInterrupt):
        server.run()
    return 0 if server.started else STARTUP_FAILURE


def server_config(
    app: Any, settings: Settings, host: str, port: int, log_level: str
) -> uvicorn.Config:
    """The uvicorn configuration `sartrust serve` runs `app` with."""
    import uvicorn

    from app.live.rooms.wire import FrameProtocol

    # permessage-deflate costs more CPU per tick message than it saves on loopback or LAN
    return uvicorn.Config(
        app,
        host=host,
        port=port,
        log_level=log_level,
        log_config=log_config(settings.log_format),
        # forwarded headers only from the proxies named (uvicorn's own default believes
        # 127.0.0.1, so any local process could claim any address)
        proxy_headers=bool(settings.forwarded_allow_ips),
        forwarded_allow_ips=settings.forwarded_allow_ips or "",
        # uvicorn's sans-I/O websockets, with a direct frame write for tick messages
        ws=FrameProtocol,
        ws_per_message_deflate=False,
        # a websocket frame is read whole before the app sees it: keep it near the protocol's
        # 4096-character limit instead of uvicorn's 16 MiB
        ws_max_size=WS_MAX_BYTES,
        # a stop waits this long for open requests, then cancels them (live views end at once)
        timeout_graceful_shutdown=STOP_GRACE_SECONDS,
    )


def _backup_or_restore(args: argparse.Namespace, database_url: str) -> int:
    import time

    from sqlalchemy.engine import make_url

    from app.data.backup import BackupError, backup, restore

    shown = make_url(database_url).render_as_string(hide_password=True)
    started = time.monotonic()
    try:
        if args.action == "backup":
            info = backup(database_url, args.out)
        else:
            info = restore(args.file, database_url)
    except BackupError as exc:
        print(f"sartrust db {args.action}: {exc}", file=sys.stderr)
        return 1
    took = time.monotonic() - started
    revision = info.revision or "(no schema)"
    if args.action == "backup":
        print(
            f"backed up {shown} to {info.path} ({info.kind}, {info.bytes} bytes, schema "
            f"{revision}) in {took:.1f} s"
        )
    else:
        print(f"restored {info.path} into {shown} (schema {revision}) in {took:.1f} s")
    return 0


def log_config(fmt: str) -> dict:
    """uvicorn's logging configuration, with the application's own loggers (the root logger,
    WARNING and above) on stderr beside uvicorn's; ``json``: one JSON object per line
    (``python-json-logger``: time, level, logger, message and any extra fields)."""
    from uvicorn.config import LOGGING_CONFIG

    config = {**LOGGING_CONFIG, "formatters": dict(LOGGING_CONFIG["formatters"])}
    config["handlers"] = {
        **LOGGING_CONFIG["handlers"],
        "root": {
            "formatter": "root",
            "class": "logging.StreamHandler",
            "stream": "ext://sys.stderr",
        },
    }
    config["formatters"]["root"] = {"format": "%(levelname)s:     %(name)s: %(message)s"}
    config["root"] = {"handlers": ["root"], "level": "WARNING"}
    if fmt == "json":
        json_formatter = {
            "()": "pythonjsonlogger.json.JsonFormatter",
            "fmt": "%(asctime)s %(levelname)s %(name)s %(message)s",
            "rename_fields": {"asctime": "time", "levelname": "level", "name": "logger"},
        }
        config["formatters"] = {
            "default": json_formatter,
            "access": json_formatter,
            "root": json_formatter,
        }
    return config


#: the exit status of a server that never started listening (uvicorn's)
STARTUP_FAILURE = 3
#: largest websocket message uvicorn reads (bytes): the protocol's limit in UTF-8, with room
WS_MAX_BYTES = 4 * 4096
#: seconds a stop waits for open HTTP requests before it cancels them (websockets are closed
#: with 1012 at once and resume elsewhere; live views end at the stop)
STOP_GRACE_SECONDS = 10

__all__ = ["WS_MAX_BYTES", "build_parser", "run"]
