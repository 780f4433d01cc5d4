"""Fixtures shared by every test folder: the databases a test may run against, the in-process
app (TestClient) on one, a folder for screenshots."""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from starlette.testclient import TestClient

from app.data.db import upgrade
from tests.pg import Cluster, start_or_skip

# Bytecode caches are written even where the environment says not to (PYTHONDONTWRITEBYTECODE,
# as on the development machines): without them every run, each xdist worker and every
# `sartrust` subprocess of a test compiles the app's modules and rewrites the asserts of every
# test module again, about 7 s of CPU per worker's collection. The caches (__pycache__/, ignored
# by git) are only read when their source is unchanged.
sys.dont_write_bytecode = False
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)


def _temporary_files_in_memory() -> None:
    """The tests' temporary files (tmp_path, the SQLite databases of in-process apps and
    servers, the PostgreSQL cluster) go to ``/dev/shm`` when it is a writable memory file
    system with 2 GiB free (not a container's 64 MB one) and ``TMPDIR`` does not say otherwise:
    every SQLite commit on a disk waits for its fsync, which the tests do not test (the code is
    the same; the kernel makes the sync free). Measured on the loaded development machine:
    tests/live with test_studies 39-43 s instead of 46 s (load average 7). ``TMPDIR=/tmp``
    keeps them on the disk."""
    shm = "/dev/shm"
    try:
        with open("/proc/mounts") as mounts:
            memory = any(line.split()[1:3] == [shm, "tmpfs"] for line in mounts)
        room = os.statvfs(shm)
    except OSError:
        return
    if (
        "TMPDIR" in os.environ
        or not memory
        or room.f_bavail * room.f_frsize < 2 * 1024**3
        or not os.access(shm, os.W_OK)
    ):
        return
    os.environ["TMPDIR"] = str(shm)  # for the xdist workers and the tests' subprocesses too
    tempfile.tempdir = None  # tempfile reads TMPDIR again


_temporary_files_in_memory()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The modules with a slow or browser test first, the others after, each module's tests
    together and in their order: on pytest-xdist's workers (``--dist worksteal``) the long tests
    then start early and the short ones fill the end, instead of a long test starting last and
    running alone. Every worker sorts the same collection the same way."""
    heavy = {
        item.module.__name__
        for item in items
        if isinstance(item, pytest.Function)
        and (item.get_closest_marker("slow") or item.get_closest_marker("browser"))
    }

    def light(item: pytest.Item) -> bool:
        module = getattr(item, "module", None)
        return module is None or module.__name__ not in heavy

    items.sort(key=light)  # stable: the collection order within each group


@pytest.fixture(scope="session", autouse=True)
def cheap_password_hashes() -> Iterator[None]:
    """Passwords hashed and checked in the test processes use argon2id at its least cost (one
    pass over 8 KiB, well under a millisecond) instead of production's ``accounts.HASHER`` (19
    MiB, two passes: about 0.1 s of a core per check, several seconds of the suite's CPU); the
    tests that depend on production's parameters or on checks taking time ask for
    :func:`production_hasher`. Servers in processes of their own always use production's."""
    from argon2 import PasswordHasher

    from app.console import accounts

    before = accounts._hasher
    accounts._hasher = PasswordHasher(time_cost=1, memory_cost=8, parallelism=1)
    yield
    accounts._hasher = before


@pytest.fixture
def production_hasher(monkeypatch: pytest.MonkeyPatch) -> None:
    """Production's argon2 parameters (``accounts.HASHER``) for this test (see
    :func:`cheap_password_hashes`); name it first (``usefixtures``), before the fixtures that
    make accounts."""
    from app.console import accounts

    monkeypatch.setattr(accounts, "_hasher", accounts.HASHER)


@pytest.fixture(scope="session")
def pg_cluster() -> Iterator[Cluster]:
    """A throwaway PostgreSQL cluster for the session (see ``tests/pg.py``)."""
    cluster = start_or_skip()
    yield cluster
    cluster.stop()


BACKENDS = [
    pytest.param("sqlite", id="sqlite"),
    pytest.param("postgresql", id="postgresql", marks=pytest.mark.postgresql),
]


@pytest.fixture(params=BACKENDS)
def database(request: pytest.FixtureRequest, tmp_path) -> str:
    """An empty database's URL: a SQLite file, then a fresh PostgreSQL database."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'db.sqlite'}"
    return request.getfixturevalue("pg_cluster").new_database()


@pytest.fixture(scope="session")
def migrated_sqlite(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A SQLite file migrated to the newest revision, once per session (per worker): tests copy
    it (:func:`migrated_sqlite_url`) instead of running every migration again (about 0.1 s of CPU
    each)."""
    return write_migrated(tmp_path_factory.mktemp("migrated") / "template.sqlite")


def write_migrated(path: Path) -> Path:
    """``path``: a new SQLite file migrated to the newest revision, all in its main file (a
    template to copy)."""
    upgrade(f"sqlite:///{path}")
    with sqlite3.connect(path) as conn:  # everything in the main file: nothing left in a WAL
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    conn.close()
    return path


@pytest.fixture
def migrated_sqlite_url(migrated_sqlite: Path, tmp_path: Path) -> str:
    """The URL of a migrated SQLite file of the test's own (a copy of :func:`migrated_sqlite`)."""
    path = tmp_path / "db.sqlite"
    shutil.copyfile(migrated_sqlite, path)
    return f"sqlite:///{path}"


@pytest.fixture(params=BACKENDS)
def migrated_database(request: pytest.FixtureRequest) -> str:
    """A database migrated to the newest revision (what a server's start makes of an empty
    one): a copy of a SQLite file, then of a PostgreSQL database, migrated once per session."""
    if request.param == "sqlite":
        return request.getfixturevalue("migrated_sqlite_url")
    return request.getfixturevalue("pg_cluster").migrated_database()


def app_settings(db_url: str, live: dict[str, Any] | None = None, **settings: Any) -> Any:
    """The settings of an in-process app on ``db_url``: game time at 10x, the thread writer and
    model fits in a thread (no writer or compute process to spawn and stop per test, a second
    or two of CPU each) unless ``live`` says otherwise; ``settings``: the others."""
    from app.live.settings import LiveSettings
    from app.web.config import Settings

    live = {"time_scale": 10.0, "writer": "thread", "compute": "thread", **(live or {})}
    return Settings(database_url=db_url, live=LiveSettings(**live), **settings)


@pytest.fixture
def start_app() -> Iterator[Callable[..., TestClient]]:
    """``start_app(settings, clock=None, **options)``: a TestClient (``options``: its own) of the
    app of ``settings`` with its lifespan started; ``clock`` replaces the wall clock (e.g. a
    ``ManualClock``). Every one is stopped after the test, the last started first."""
    from app.web.main import create_app

    started: list[TestClient] = []

    def start(settings: Any, clock: Any = None, **options: Any) -> TestClient:
        client = TestClient(create_app(settings, clock=clock), **options)
        client.__enter__()
        started.append(client)
        return client

    yield start
    for client in reversed(started):
        client.__exit__(None, None, None)


@pytest.fixture
def sartrust_here(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> Callable[..., subprocess.CompletedProcess[str]]:
    """``sartrust_here(*args, cwd=None, env=None)``: the ``sartrust`` command's entry point
    (``app.cli.main``, what the console script calls) run in this process, in ``cwd``, with
    ``env`` over an environment without ``SARTRUST_`` variables; its exit status and what it
    printed, as ``subprocess.run`` gives them. For the tests of what a command prints and
    returns, where its process is not what is tested (a process of its own costs about 0.7 s of
    CPU for its imports); ``SystemExit`` is turned into the status a process would exit with."""
    from app.cli import main

    def run(
        *args: str, cwd: Path | None = None, env: dict[str, str] | None = None
    ) -> subprocess.CompletedProcess[str]:
        with monkeypatch.context() as patch:
            for name in [n for n in os.environ if n.startswith("SARTRUST_")]:
                patch.delenv(name)
            for name, value in (env or {}).items():
                patch.setenv(name, value)
            if cwd is not None:
                patch.chdir(cwd)
            capsys.readouterr()
            try:
                code: int = main(list(args))
            except SystemExit as exc:  # argparse's errors, ``raise SystemExit("message")``
                if isinstance(exc.code, str):
                    print(exc.code, file=sys.stderr)
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            out = capsys.readouterr()
        return subprocess.CompletedProcess(["sartrust", *args], code, out.out, out.err)

    return run


@pytest.fixture
def shots(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Directory for screenshots (SARTRUST_SHOTS to keep them somewhere)."""
    where = os.environ.get("SARTRUST_SHOTS")
    if where:
        path = Path(where)
        path.mkdir(parents=True, exist_ok=True)
        return path
    return tmp_path_factory.mktemp("shots")
