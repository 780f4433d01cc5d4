"""A real study server in a subprocess (``sartrust serve``) on a free port, for bots and pages."""

from __future__ import annotations

import atexit
import functools
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from tests.live.server_process import free_port, kill_tree, notify_socket, wait_ready

REPO = Path(__file__).resolve().parents[2]

SHORT = """\
name: {name}
practice: {{min_trials: 1, max_trials: 2}}
main: {{trials_per_condition: {trials}}}
game: {{time_limit: {limit}, explosion_time_min: {exp_min}, explosion_time_max: {exp_max}}}
{extra}
"""


@dataclass
class Server:
    url: str
    db: Path
    protocol: Path
    process: subprocess.Popen
    log: Any = None
    #: the database's URL (default: the SQLite file ``db``)
    db_url: str | None = None

    @property
    def database_url(self) -> str:
        return self.db_url or f"sqlite:///{self.db}"

    def sql(self, query: str, *args: object) -> list[tuple]:
        """``query`` with ``?`` placeholders, on SQLite or PostgreSQL; JSON values as text."""
        from sqlalchemy import create_engine

        from tests.live.conftest import as_stored

        engine = create_engine(self.database_url)
        if engine.dialect.paramstyle != "qmark":
            query = query.replace("%", "%%").replace("?", "%s")
        try:
            with engine.connect() as con:
                rows = con.exec_driver_sql(query, tuple(args)).fetchall()
                return [tuple(as_stored(v) for v in row) for row in rows]
        finally:
            engine.dispose()


@functools.cache
def migrated_template() -> Path:
    """A SQLite file migrated to the newest revision, made once per process (per xdist worker)
    and removed at its exit: :func:`start_server`'s servers start on a copy of it, which their
    start leaves alone (``upgrade`` of a database at the newest revision), instead of running
    every migration (about 0.3 s of CPU and Alembic's imports per server). The servers that
    migrate an empty database at their start are those given a ``db_url`` (the ``database``
    fixture's), and the migrations have their own tests (tests/data/test_schema.py)."""
    from tests.conftest import write_migrated

    folder = Path(tempfile.mkdtemp(prefix="sartrust-template-"))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return write_migrated(folder / "template.sqlite")


def start_server(
    tmp: Path,
    *,
    name: str,
    trials: int = 1,
    limit: float = 40.0,
    time_scale: float = 40.0,
    extra: str = "",
    db_url: str | None = None,
    main: str = "",
    language: str | None = None,
) -> Server:
    """A server of a short protocol named `name` (with the protocol's lines `extra`, the
    settings `main` of its main section and, if given, its pages' `language`) on `db_url`, by
    default a SQLite file of its own in `tmp` that starts as a copy of
    :func:`migrated_template`."""
    if language is not None:
        extra = f"language: {language}\n{extra}"
    protocol = tmp / f"{name}.yaml"
    text = SHORT.format(
        name=name, trials=trials, limit=limit, exp_min=0.6 * limit, exp_max=0.9 * limit,
        extra=extra,
    )  # fmt: skip
    if main:  # more settings of the main section
        text = text.replace(
            f"trials_per_condition: {trials}}}", f"trials_per_condition: {trials}, {main}}}"
        )
    protocol.write_text(text)
    db = tmp / f"{name}.sqlite"
    if db_url is None and not db.exists():  # a server started again keeps its database
        shutil.copyfile(migrated_template(), db)
    port = free_port()
    args = ["--protocol", str(protocol), "--time-scale", str(time_scale)]
    process, log = serve(port, db_url or f"sqlite:///{db}", args, tmp / f"{name}.log")
    return Server(f"http://127.0.0.1:{port}", db, protocol, process, log, db_url)


def serve(port: int, db_url: str, args: list[str], log_path: Path) -> tuple[subprocess.Popen, Any]:
    """``sartrust serve`` on ``port`` and ``db_url`` (with ``args``), once it listens (its
    ``READY=1``); the process and its open log (close it when the process is done)."""
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    log = open(log_path, "w")  # noqa: SIM115 - the caller's
    cmd = [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--db", db_url,
           "--log-level", "warning", *args]  # fmt: skip
    with notify_socket() as (address, sock):
        process = subprocess.Popen(
            cmd,
            cwd=REPO,
            env={**env, "NOTIFY_SOCKET": address},
            stdout=subprocess.DEVNULL,
            stderr=log,
        )
        try:
            wait_ready(sock, process, 60, log_path)
        except BaseException:
            kill_tree(process)
            log.close()
            raise
    return process, log


def stop_server(server: Server) -> None:
    server.process.send_signal(signal.SIGTERM)
    try:
        server.process.wait(timeout=15)
    except subprocess.TimeoutExpired:
        server.process.kill()
        server.process.wait()
    if server.log is not None:
        server.log.close()


@pytest.fixture(
    scope="session",
    params=[
        pytest.param("sqlite", id="sqlite"),
        pytest.param("postgresql", id="postgresql", marks=pytest.mark.postgresql),
    ],
)
def study_server(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Server]:
    """A short protocol (1 practice minimum, 1 trial per condition, 40 s games) at 40x, on
    SQLite, then on PostgreSQL."""
    db_url = None
    if request.param == "postgresql":
        db_url = request.getfixturevalue("pg_cluster").new_database()
    server = start_server(tmp_path_factory.mktemp("study"), name="short", db_url=db_url)
    yield server
    stop_server(server)
