"""``sartrust check``: a pre-flight check of a server's configuration, printing what to fix.

Each check prints one line — ``ok``, ``warn`` or ``FIX`` — with what it found or what to do:
the configuration (``SARTRUST_*`` and the flags), the secret key, the database (reachable,
writable, its schema revision against this version's), the free disk space beside a SQLite
database, the trusted-proxy setting, the protocols, the system clock. The exit status is 1 when
anything needs fixing, else 0. Nothing is changed (the write check is rolled back).
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

GIB = 1024**3
#: free space beside a SQLite database below which the check says FIX (and warns below 5x)
MIN_FREE_BYTES = 1 * GIB
#: seconds between this machine's clock and the database server's before a warning
MAX_CLOCK_SKEW = 2.0
#: adjtimex(2)'s clock state when the kernel's clock is not synchronized
TIME_ERROR = 5


@dataclass(frozen=True)
class Finding:
    level: str  # "ok" | "warn" | "FIX"
    what: str
    detail: str


def build_parser(command: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sartrust check",
        description="check a server's configuration before starting it (what `sartrust serve` "
        "with the same environment and flags would use) and print what to fix",
    )
    parser.add_argument("--db", default=None, help="SQLAlchemy URL (default: the server's)")
    parser.add_argument("--protocol", default=None, help="study protocol file")
    parser.add_argument(
        "--forwarded-allow-ips", default=None, help="the proxies `sartrust serve` would trust"
    )
    return parser


def run(args: argparse.Namespace) -> int:
    findings = list(check(args))
    width = max(len(f.what) for f in findings)
    for f in findings:
        print(f"{f.level:<5} {f.what:<{width}}  {f.detail}")
    fix = sum(f.level == "FIX" for f in findings)
    warn = sum(f.level == "warn" for f in findings)
    print(f"\n{fix} to fix, {warn} warning{'s' if warn != 1 else ''}")
    return 1 if fix else 0


def check(args: argparse.Namespace) -> Iterator[Finding]:
    from pydantic import ValidationError

    from app.web.config import InsecureConfiguration, Settings

    try:
        settings = Settings()
        changes: dict[str, Any] = {}
        if args.db:
            changes["database_url"] = args.db
        if args.protocol:
            changes["protocol"] = Path(args.protocol)
        if args.forwarded_allow_ips is not None:
            changes["forwarded_allow_ips"] = args.forwarded_allow_ips
        settings = settings.model_copy(update=changes)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()
        )
        yield Finding("FIX", "configuration", f"the SARTRUST_* settings are invalid: {problems}")
        return
    yield Finding(
        "ok", "configuration",
        f"environment {settings.environment}, hosting {settings.hosting.mode}",
    )  # fmt: skip
    try:
        settings.check_secret()
    except InsecureConfiguration as exc:
        yield Finding("FIX", "secret key", " ".join(line.strip() for line in str(exc).splitlines()))
    else:
        if settings.environment == "production":
            yield Finding("ok", "secret key", "set, long enough, not a default")
        else:
            yield Finding(
                "warn", "secret key",
                f"environment {settings.environment}: a random key per process; for a real "
                "study set SARTRUST_ENVIRONMENT=production and SARTRUST_SECRET_KEY",
            )  # fmt: skip
    yield from _database(settings.database_url)
    yield from _proxy(settings)
    yield from _protocols(settings.protocol)
    yield from _clock(settings.database_url)


def _database(url: str) -> Iterator[Finding]:
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import SQLAlchemyError

    from app.data.db import NotWritable, check_writable, is_sqlite, make_engine

    shown = make_url(url).render_as_string(hide_password=True)
    if is_sqlite(url):
        database = make_url(url).database or ""
        folder = Path(database).resolve().parent if database else Path.cwd()
        if not folder.is_dir():
            yield Finding("FIX", "database", f"{shown}: the folder {folder} does not exist")
            return
        free = shutil.disk_usage(folder).free
        level = "FIX" if free < MIN_FREE_BYTES else "warn" if free < 5 * MIN_FREE_BYTES else "ok"
        advice = "" if level == "ok" else f" (below {5 * MIN_FREE_BYTES // GIB} GiB: free some)"
        yield Finding(level, "disk space", f"{free / GIB:.1f} GiB free in {folder}{advice}")
        if database and not Path(database).exists():
            import os

            if not os.access(folder, os.W_OK):
                yield Finding("FIX", "database", f"{shown}: the folder {folder} is not writable")
            else:
                yield Finding(
                    "ok", "database",
                    f"{shown} does not exist yet: the server creates it (schema {_head()})",
                )  # fmt: skip
            return
    else:
        yield Finding(
            "ok", "disk space", "PostgreSQL keeps its data on the database server: watch it there"
        )
    from alembic.runtime.migration import MigrationContext

    engine = make_engine(url)
    try:
        try:
            with engine.connect() as conn:
                current = MigrationContext.configure(conn).get_current_revision()
        except SQLAlchemyError as exc:
            orig = getattr(exc, "orig", None)  # the driver's error, when there is one
            reason = str(orig if orig else exc).strip().splitlines()[0]
            yield Finding("FIX", "database", f"{shown} cannot be reached: {reason}")
            return
        try:
            check_writable(engine)
        except NotWritable as exc:
            yield Finding("FIX", "database", f"{shown} cannot be written: {exc}")
            return
    finally:
        engine.dispose()
    head = _head()
    if current is None:
        state = f"empty: the server creates the schema ({head}) on start"
        level = "ok"
    elif current == head:
        state, level = f"schema {current}, this version's", "ok"
    elif current in _revisions():
        state = f"schema {current}, older than this version's {head}: the server migrates it on start (back it up first: sartrust db backup)"
        level = "warn"
    else:
        state = f"schema {current} is unknown to this version (a newer SARTrust wrote it): install that version"
        level = "FIX"
    yield Finding(level, "database", f"{shown} reachable and writable; {state}")


def _head() -> str | None:
    from alembic.script import ScriptDirectory

    from app.data.db import alembic_config

    return ScriptDirectory.from_config(alembic_config("sqlite://")).get_current_head()


def _revisions() -> set[str]:
    from alembic.script import ScriptDirectory

    from app.data.db import alembic_config

    script = ScriptDirectory.from_config(alembic_config("sqlite://"))
    return {rev.revision for rev in script.walk_revisions()}


def _proxy(settings: Any) -> Iterator[Finding]:
    allowed = settings.forwarded_allow_ips
    https = (settings.public_url or "").startswith("https://")
    if allowed and "*" in allowed.split(","):
        yield Finding(
            "warn", "proxy",
            "forwarded headers believed from every address ('*'): any client can claim any "
            "address and scheme; name the proxy's address instead",
        )  # fmt: skip
    elif allowed:
        yield Finding("ok", "proxy", f"forwarded headers believed from {allowed}")
    elif https:
        yield Finding(
            "FIX", "proxy",
            f"SARTRUST_PUBLIC_URL is {settings.public_url} but no proxy is trusted: behind a "
            "TLS proxy set --forwarded-allow-ips (SARTRUST_FORWARDED_ALLOW_IPS) to its address, "
            "or the login cookie is not Secure and every limit counts the proxy",
        )  # fmt: skip
    else:
        yield Finding(
            "ok", "proxy",
            "no proxy trusted: right when participants connect to the server directly",
        )  # fmt: skip


def _protocols(protocol: Path | None) -> Iterator[Finding]:
    from app.study.protocol import PROTOCOL_DIR, ProtocolError, load_protocol

    try:
        chosen = load_protocol(protocol)
    except ProtocolError as exc:
        yield Finding("FIX", "protocol", str(exc))
    else:
        yield Finding(
            "ok", "protocol",
            f"{protocol or 'the default'}: study {chosen.name!r}, conditions "
            f"{', '.join(c.id for c in chosen.main.conditions)}",
        )  # fmt: skip
    broken = []
    shipped = sorted(PROTOCOL_DIR.glob("*.yaml"))
    for path in shipped:
        try:
            load_protocol(path)
        except ProtocolError as exc:
            broken.append(str(exc))
    if broken:
        yield Finding("FIX", "shipped protocols", "; ".join(broken) + " (reinstall the package)")
    else:
        yield Finding("ok", "shipped protocols", f"{len(shipped)} load ({PROTOCOL_DIR})")


def clock_synchronized() -> bool | None:
    """Whether the kernel says the system clock is synchronized (adjtimex(2)); None if it
    cannot be asked."""
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        buf = ctypes.create_string_buffer(512)  # struct timex, modes = 0: read only
        state = libc.adjtimex(buf)
    except (OSError, AttributeError):
        return None
    if state < 0:
        return None
    return state != TIME_ERROR


def _clock(url: str) -> Iterator[Finding]:
    synced = clock_synchronized()
    if synced is None:
        yield Finding("warn", "clock", "cannot ask the kernel whether the clock is synchronized")
    elif synced:
        yield Finding("ok", "clock", "the system clock is synchronized (NTP)")
    else:
        yield Finding(
            "warn", "clock",
            "the kernel says the system clock is not synchronized: enable NTP (Debian: apt "
            "install systemd-timesyncd, or chrony); event times are stamped with this clock",
        )  # fmt: skip
    if url.startswith("postgresql"):
        from sqlalchemy.exc import SQLAlchemyError

        from app.data.db import database_clock, make_engine

        engine = make_engine(url)
        try:
            with engine.connect() as conn:
                before = time.time()
                db_now = database_clock(conn)
                after = time.time()
        except SQLAlchemyError:
            return  # the database finding says why
        finally:
            engine.dispose()
        skew = float(db_now) - (before + after) / 2
        level = "ok" if abs(skew) <= MAX_CLOCK_SKEW else "warn"
        yield Finding(
            level, "database clock",
            f"{skew:+.2f} s from this machine's (leases run on the database's clock; "
            "timestamps on this one's)",
        )  # fmt: skip


__all__ = ["Finding", "build_parser", "check", "clock_synchronized", "run"]
