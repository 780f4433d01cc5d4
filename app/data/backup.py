"""``sartrust db backup`` and ``sartrust db restore``: a consistent copy of a live database.

SQLite: the online backup API (:meth:`sqlite3.Connection.backup`) copies every page in one step,
inside one read transaction. Under WAL a reader does not block the server's writer, so the copy
is a snapshot of one instant — every transaction committed before it started, none half — while
trials keep running. The copy is written beside the target as ``FILE.partial``, switched to a
rollback journal (one self-contained file), checked (``PRAGMA integrity_check``) and renamed to
``FILE`` only when complete.

PostgreSQL: ``pg_dump --format=custom``, which reads the whole database in one repeatable-read
transaction (a snapshot, without locking writers out); restored with ``pg_restore`` in a single
transaction. The password travels in ``PGPASSWORD``, never on a command line.

A backup restores only into an *empty* database of the same kind (a new SQLite file; a database
just made with ``createdb``): restoring never overwrites data. The server migrates a restored
database forward on start, as any other.
"""

from __future__ import annotations

import glob
import os
import shutil
import sqlite3
import subprocess
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy.engine import URL, make_url

SQLITE_MAGIC = b"SQLite format 3\x00"
PG_MAGIC = b"PGDMP"


class BackupError(RuntimeError):
    """A backup or restore that cannot be done (the message says why); nothing was changed."""


@dataclass(frozen=True)
class BackupInfo:
    kind: str  # "sqlite" | "postgresql"
    path: Path
    bytes: int
    revision: str | None  # the schema revision (alembic) in the copy


def _kind(url: URL) -> str:
    backend = url.get_backend_name()
    if backend in ("sqlite", "postgresql"):
        return backend
    raise BackupError(f"backups support SQLite and PostgreSQL URLs, not {backend!r}")


def _sqlite_file(url: URL) -> Path:
    if not url.database or url.database == ":memory:" or url.database.startswith("file:"):
        raise BackupError("an in-memory SQLite database has nothing to back up")
    return Path(url.database)


def _revision_sqlite(con: sqlite3.Connection) -> str | None:
    try:
        row = con.execute("SELECT version_num FROM alembic_version").fetchone()
    except sqlite3.DatabaseError:
        return None
    return row[0] if row else None


def pg_tool(name: str) -> str:
    """``pg_dump`` / ``pg_restore``: from PATH (Debian's wrapper picks the newest), else the
    newest of Debian's versioned folders."""
    found = shutil.which(name)
    if found:
        return found
    versions = sorted(
        glob.glob(f"/usr/lib/postgresql/*/bin/{name}"),
        key=lambda p: float(Path(p).parts[-3]) if Path(p).parts[-3].isdigit() else 0.0,
    )
    if versions:
        return versions[-1]
    raise BackupError(
        f"{name} not found: install PostgreSQL's client programs (Debian: apt install "
        "postgresql-client), of the server's version or newer"
    )


def _libpq(url: URL) -> tuple[str, dict[str, str]]:
    """A libpq connection URI for ``url`` (no driver, no password) and the environment with the
    password."""
    env = dict(os.environ)
    if url.password is not None:
        env["PGPASSWORD"] = str(url.password)
    plain = url.set(drivername="postgresql", password=None)
    return plain.render_as_string(hide_password=False), env


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def backup(database_url: str, out: str | Path) -> BackupInfo:
    """Write a consistent copy of the database at ``database_url`` to ``out`` (which must not
    exist); the server may keep running."""
    url = make_url(database_url)
    kind = _kind(url)
    out = Path(out)
    if out.exists():
        raise BackupError(f"{out} exists; give a new file name (backups never overwrite)")
    if not out.parent.is_dir():
        raise BackupError(f"the folder {out.parent} does not exist")
    partial = out.with_name(out.name + ".partial")
    partial.unlink(missing_ok=True)
    try:
        if kind == "sqlite":
            revision = _backup_sqlite(_sqlite_file(url), partial)
        else:
            revision = _backup_pg(url, partial)
        with open(partial, "rb") as f:
            os.fsync(f.fileno())
        os.replace(partial, out)
        _fsync_dir(out.parent)
    finally:
        partial.unlink(missing_ok=True)
    return BackupInfo(kind, out, out.stat().st_size, revision)


def _backup_sqlite(source: Path, partial: Path) -> str | None:
    if not source.is_file():
        raise BackupError(f"no SQLite database at {source}")
    src = sqlite3.connect(source)
    try:
        src.execute("PRAGMA busy_timeout=10000")
        dst = sqlite3.connect(partial)
        try:
            src.backup(dst)  # pages=-1: all pages in one step, one read transaction
            dst.execute("PRAGMA journal_mode=DELETE")  # one self-contained file
            check = dst.execute("PRAGMA integrity_check").fetchone()[0]
            if check != "ok":
                raise BackupError(f"the copy of {source} failed its integrity check: {check}")
            return _revision_sqlite(dst)
        finally:
            dst.close()
    except sqlite3.DatabaseError as exc:
        raise BackupError(f"cannot back up {source}: {exc}") from None
    finally:
        src.close()


def _backup_pg(url: URL, partial: Path) -> str | None:
    uri, env = _libpq(url)
    cmd = [pg_tool("pg_dump"), "--format=custom", f"--file={partial}", uri]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise BackupError(f"pg_dump failed: {done.stderr.strip()}")
    return _revision_url(url.render_as_string(hide_password=False))


def _revision_url(database_url: str) -> str | None:
    from app.data.db import current_revision

    return current_revision(database_url)


def backup_kind(path: Path) -> str:
    """``"sqlite"`` or ``"postgresql"`` from the file's first bytes; BackupError otherwise."""
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError as exc:
        raise BackupError(f"cannot read {path}: {exc.strerror or exc}") from None
    if head.startswith(SQLITE_MAGIC):
        return "sqlite"
    if head.startswith(PG_MAGIC):
        return "postgresql"
    raise BackupError(f"{path} is not a SARTrust backup (neither a SQLite file nor a pg_dump)")


def restore(path: str | Path, database_url: str) -> BackupInfo:
    """Restore the backup ``path`` into the empty database at ``database_url``."""
    path = Path(path)
    url = make_url(database_url)
    kind = _kind(url)
    found = backup_kind(path)
    if found != kind:
        raise BackupError(
            f"{path} is a {found} backup; it restores into a {found} URL, not {kind} "
            "(to move between them, export the data instead)"
        )
    if kind == "sqlite":
        target = _sqlite_file(url)
        _restore_sqlite(path, target)
    else:
        _restore_pg(path, url)
    return BackupInfo(kind, path, path.stat().st_size, _revision_url(database_url))


def _restore_sqlite(path: Path, target: Path) -> None:
    if target.exists() and target.stat().st_size > 0:
        raise BackupError(
            f"{target} exists: restore into a new file (stop the server and move the old "
            "database aside first); restoring never overwrites a database"
        )
    if not target.parent.is_dir():
        raise BackupError(f"the folder {target.parent} does not exist")
    src = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        check = src.execute("PRAGMA integrity_check").fetchone()[0]
        if check != "ok":
            raise BackupError(f"{path} failed its integrity check: {check}")
        partial = target.with_name(target.name + ".partial")
        partial.unlink(missing_ok=True)
        dst = sqlite3.connect(partial)
        try:
            src.backup(dst)
        finally:
            dst.close()
        with open(partial, "rb") as f:
            os.fsync(f.fileno())
        os.replace(partial, target)
        _fsync_dir(target.parent)
    except sqlite3.DatabaseError as exc:
        raise BackupError(f"cannot restore {path}: {exc}") from None
    finally:
        src.close()


def _restore_pg(path: Path, url: URL) -> None:
    from sqlalchemy import text

    from app.data.db import make_engine

    engine = make_engine(url.render_as_string(hide_password=False))
    try:
        with engine.connect() as conn:
            tables = conn.execute(
                text(
                    "SELECT count(*) FROM information_schema.tables "
                    "WHERE table_schema NOT IN ('pg_catalog', 'information_schema')"
                )
            ).scalar_one()
    except Exception as exc:
        raise BackupError(f"cannot reach the database: {exc}") from None
    finally:
        engine.dispose()
    if tables:
        raise BackupError(
            f"the database {url.database} has {tables} tables: restore into an empty one "
            "(createdb NEW); restoring never overwrites a database"
        )
    uri, env = _libpq(url)
    cmd = [
        pg_tool("pg_restore"), "--no-owner", "--no-privileges", "--exit-on-error",
        "--single-transaction", f"--dbname={uri}", str(path),
    ]  # fmt: skip
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise BackupError(f"pg_restore failed (nothing restored): {done.stderr.strip()}")


__all__ = ["BackupError", "BackupInfo", "backup", "backup_kind", "pg_tool", "restore"]
