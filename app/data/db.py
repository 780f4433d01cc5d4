"""Database engine, sessions and migrations.

SQLite gets WAL journaling, foreign keys and a busy timeout on every connection (a pragma on
connect); any other SQLAlchemy URL (PostgreSQL: ``postgresql+psycopg://...``) is used as is.
The schema comes only from Alembic (``migrations/``): :func:`upgrade` is run on server start and
by ``sartrust db upgrade``.
"""

from __future__ import annotations

import functools
from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from app.shipped import shipped_dir

MIGRATIONS_DIR = shipped_dir("migrations")


def is_sqlite(url: str) -> bool:
    return make_url(url).get_backend_name() == "sqlite"


def make_engine(url: str, *, sqlite_synchronous: str = "FULL", **kwargs: Any) -> Engine:
    """An engine for ``url``; SQLite connections are switched to WAL on connect."""
    if is_sqlite(url):
        if sqlite_synchronous not in ("FULL", "NORMAL"):
            raise ValueError(
                f"sqlite_synchronous must be FULL or NORMAL, not {sqlite_synchronous!r}"
            )
        kwargs.setdefault("connect_args", {}).setdefault("check_same_thread", False)
        engine = create_engine(url, **kwargs)

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
            cursor = dbapi_connection.cursor()
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute(f"PRAGMA synchronous={sqlite_synchronous}")
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.execute("PRAGMA busy_timeout=5000")
            cursor.close()

        return engine
    kwargs.setdefault("pool_pre_ping", True)
    return create_engine(url, **kwargs)


def no_auto_checkpoint(engine: Engine) -> None:
    """SQLite: no WAL checkpoint inside a commit on ``engine``'s connections from now on (its
    owner runs them, :func:`wal_checkpoint`)."""

    @event.listens_for(engine, "connect")
    def _no_auto_checkpoint(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.execute("PRAGMA wal_autocheckpoint=0")


def wal_checkpoint(conn: Connection) -> int:
    """SQLite: a PASSIVE WAL checkpoint (it runs beside a committing transaction); how many pages
    it copied into the database."""
    row = conn.exec_driver_sql("PRAGMA wal_checkpoint(PASSIVE)").fetchone()
    return int(row[2]) if row is not None and row[2] is not None else 0


class NotWritable(RuntimeError):
    """The database cannot be written (read-only file or mount, full disk, refused)."""


def check_writable(engine: Engine) -> None:
    """Write (and roll back) one row's worth in a real transaction; :class:`NotWritable` if the
    database refuses. A read-only SQLite file or mount, a full disk or a read-only PostgreSQL
    role all fail here, where a read would not."""
    from sqlalchemy import text
    from sqlalchemy.exc import SQLAlchemyError

    try:
        with engine.connect() as conn:
            trans = conn.begin()
            try:
                # a table made and dropped: a real write, on an empty database too (on
                # PostgreSQL a temporary one: workers probing at once must not collide)
                temp = "TEMPORARY " if conn.dialect.name == "postgresql" else ""
                conn.execute(text(f"CREATE {temp}TABLE IF NOT EXISTS sartrust_probe (x INTEGER)"))
                conn.execute(text("DROP TABLE sartrust_probe"))
                trans.commit()
            except BaseException:
                trans.rollback()
                raise
    except SQLAlchemyError as exc:
        orig = getattr(exc, "orig", None)  # the driver's error, when there is one
        raise NotWritable(str(orig if orig else exc)) from None


#: SQLite result codes of a storage failure: read-only, I/O error, disk full, cannot open
_SQLITE_STORAGE_CODES = {8, 10, 13, 14}
#: PostgreSQL SQLSTATEs of a storage failure: read-only transaction (a standby, a read-only
#: database or role), insufficient resources (53xxx: disk full, out of memory), I/O error, a
#: lost connection (08xxx) and the server shutting down or starting (57P0x)
_PG_STORAGE_STATES = ("25006", "53", "58030", "08", "57P0")
_STORAGE_PHRASES = (
    "no space left on device", "disk is full", "readonly database", "read-only transaction",
    "disk i/o error", "unable to open database file",
)  # fmt: skip


def storage_failure(exc: BaseException) -> str | None:
    """Why ``exc`` means the database cannot be written now (full disk, read-only file, mount or
    database, I/O error), in a few words; None for any other error (a bug, a constraint).

    These are conditions that pass: once space returns or the database is writable again, the
    same write succeeds."""
    orig = getattr(exc, "orig", None) or exc
    if getattr(exc, "connection_invalidated", False):
        return f"the connection to the database was lost ({str(orig).splitlines()[0]})"
    code = getattr(orig, "sqlite_errorcode", None)
    if code is not None:
        if code & 0xFF in _SQLITE_STORAGE_CODES:
            return str(orig)
        return None
    state = getattr(orig, "sqlstate", None)
    if isinstance(state, str) and state.startswith(_PG_STORAGE_STATES):
        return str(orig).splitlines()[0] if str(orig) else state
    text = str(orig).lower()  # an error known only by its text (from the writer process)
    if any(phrase in text for phrase in _STORAGE_PHRASES):
        return str(orig).splitlines()[0]
    return None


def database_clock(conn: Connection) -> float:
    """PostgreSQL's clock now, in seconds since the epoch (``clock_timestamp()``)."""
    return float(conn.execute(text("SELECT extract(epoch FROM clock_timestamp())")).scalar_one())


def session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


def alembic_config(url: str) -> Any:
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    cfg.attributes["configure_logger"] = False
    return cfg


#: PostgreSQL advisory lock held while migrating: workers starting together migrate in turn
MIGRATION_LOCK = (0x5A51, 0)


def upgrade(url: str, revision: str = "head") -> None:
    """Apply the migrations to ``revision`` (default the newest); a database already at the
    newest is left alone without running Alembic's environment (every server start calls this)."""
    from alembic import command

    if revision == "head" and current_revision(url) == _head():
        return
    if not url.startswith("postgresql"):
        command.upgrade(alembic_config(url), revision)
        return
    from sqlalchemy import text

    key = {"a": MIGRATION_LOCK[0], "b": MIGRATION_LOCK[1]}
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            conn.execute(text("SELECT pg_advisory_lock(:a, :b)"), key)
            conn.commit()
            try:
                command.upgrade(alembic_config(url), revision)
            finally:
                conn.execute(text("SELECT pg_advisory_unlock(:a, :b)"), key)
                conn.commit()
    finally:
        engine.dispose()


@functools.cache
def _head() -> str | None:
    """The newest revision of the migrations this process ships (read once)."""
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(alembic_config("sqlite://")).get_current_head()


def current_revision(url: str) -> str | None:
    from alembic.runtime.migration import MigrationContext

    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            return MigrationContext.configure(conn).get_current_revision()
    finally:
        engine.dispose()


__all__ = [
    "MIGRATIONS_DIR",
    "NotWritable",
    "check_writable",
    "current_revision",
    "database_clock",
    "is_sqlite",
    "make_engine",
    "no_auto_checkpoint",
    "session_factory",
    "storage_failure",
    "upgrade",
    "wal_checkpoint",
]
