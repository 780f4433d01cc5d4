"""A throwaway PostgreSQL cluster for the tests: Debian's ``initdb`` / ``pg_ctl`` in a temp folder.

One cluster per test session (per xdist worker), listening on a free loopback port with trust
authentication and no fsync (it is deleted afterwards); each test gets a database of its own.
PostgreSQL refuses to run as root, so as root the cluster runs as the ``postgres`` user that
Debian's package creates. ``scripts/setup.sh`` installs the package when it is missing.

When no PostgreSQL is installed the PostgreSQL variants are skipped, except under CI
(``CI`` set), where that is an error: CI must run them.
"""

from __future__ import annotations

import glob
import itertools
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

_names = itertools.count()


def _bin_dir() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=_version)
    if found:
        return Path(found[-1]).parent
    initdb = shutil.which("initdb")
    return Path(initdb).parent if initdb else None


def _version(path: str) -> float:
    try:
        return float(Path(path).parts[-3])
    except ValueError:
        return 0.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    def __init__(self) -> None:
        bin_dir = _bin_dir()
        if bin_dir is None:
            raise FileNotFoundError("no PostgreSQL server found (initdb); run scripts/setup.sh")
        self.bin = bin_dir
        self.root = Path(tempfile.mkdtemp(prefix="sartrust-pg-"))
        self.data = self.root / "data"
        self.port = _free_port()
        self.user: str | None = None
        self._migrated: str | None = None  # the template of migrated_database()
        if os.geteuid() == 0:
            self.user = "postgres"
            pw = pwd.getpwnam(self.user)
            os.chown(self.root, pw.pw_uid, pw.pw_gid)

    def _run(self, *cmd: str, timeout: float = 120) -> None:
        argv = [str(self.bin / cmd[0]), *cmd[1:]]
        if self.user is not None:
            argv = ["runuser", "-u", self.user, "--", *argv]
        subprocess.run(argv, check=True, capture_output=True, timeout=timeout)

    def start(self, *, durable: bool = False) -> Cluster:
        """Start the cluster; ``durable`` keeps PostgreSQL's fsync and synchronous commits on
        (the benchmarks measure what a real deployment pays; the tests need not)."""
        self._run("initdb", "-D", str(self.data), "-U", "postgres", "--auth=trust", "-E", "UTF8",
                  "--no-sync")  # fmt: skip
        options = (
            f"-c listen_addresses=127.0.0.1 -c port={self.port} "
            f"-c unix_socket_directories={self.root} -c max_connections=200"
        )
        if not durable:
            options += " -c fsync=off -c synchronous_commit=off -c full_page_writes=off"
        self._run("pg_ctl", "-D", str(self.data), "-o", options, "-l",
                  str(self.root / "log"), "-w", "-t", "60", "start")  # fmt: skip
        return self

    def stop(self) -> None:
        try:
            self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop", timeout=60)
        finally:
            shutil.rmtree(self.root, ignore_errors=True)

    def url(self, database: str = "postgres") -> str:
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{database}"

    def new_database(self, template: str | None = None) -> str:
        """A new database, empty or a copy of database ``template``; its SQLAlchemy URL."""
        import psycopg

        name = f"t{os.getpid()}_{next(_names)}_{int(time.time() * 1000) % 100000}"
        copy = f' TEMPLATE "{template}"' if template else ""
        with psycopg.connect(f"host=127.0.0.1 port={self.port} user=postgres dbname=postgres",
                             autocommit=True) as conn:  # fmt: skip
            conn.execute(f'CREATE DATABASE "{name}"{copy}')
        return self.url(name)

    def migrated_database(self) -> str:
        """A new database migrated to the newest revision: a copy of one migrated once for the
        cluster (PostgreSQL copies a template database far faster than the migrations run)."""
        if self._migrated is None:
            from app.data.db import upgrade

            url = self.new_database()
            upgrade(url)  # its engine is disposed: nobody is connected to the template
            self._migrated = url.rsplit("/", 1)[1]
        return self.new_database(template=self._migrated)


def start_or_skip() -> Cluster:
    try:
        return Cluster().start()
    except (FileNotFoundError, KeyError, subprocess.CalledProcessError) as exc:
        detail = getattr(exc, "stderr", b"") or b""
        reason = f"PostgreSQL could not be started: {exc} {detail.decode(errors='replace')[-500:]}"
        if os.environ.get("CI"):
            raise RuntimeError(reason) from exc
        pytest.skip(reason)
