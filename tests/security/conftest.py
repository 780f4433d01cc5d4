"""An app with chosen client limits, through TestClient (SQLite; limits do not touch the DB)."""

from __future__ import annotations

import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from starlette.testclient import TestClient

from app.live.settings import LiveSettings
from app.web.config import Settings
from app.web.limits import ClientLimits
from app.web.main import create_app
from tests.live.conftest import query  # noqa: F401


@pytest.fixture
def db_url(migrated_sqlite_url) -> str:
    """A migrated SQLite file (``tests/conftest.py``)."""
    return migrated_sqlite_url


@pytest.fixture
def make_app(db_url) -> Iterator[Callable[..., Any]]:
    """``make_app(limits={...}, live={...})``: a started app; ``client(app, address)``."""
    started: list[TestClient] = []

    def make(limits: dict | None = None, live: dict | None = None, **settings: Any) -> Any:
        # the thread writer: no writer process to spawn and stop per test
        live = {"time_scale": 10.0, "writer": "thread", **(live or {})}
        app = create_app(
            Settings(
                database_url=db_url,
                live=LiveSettings(**live),
                limits=ClientLimits(**(limits or {})),
                **settings,
            )
        )
        first = TestClient(app)
        first.__enter__()
        started.append(first)
        return app

    yield make
    for client in reversed(started):
        client.__exit__(None, None, None)


def client(app: Any, address: str = "10.0.0.1") -> TestClient:
    """A client of the started ``app`` from ``address`` (its own cookies)."""
    return TestClient(app, client=(address, 40000))


@pytest.fixture
def mount(tmp_path) -> Iterator[Path]:
    """A real 4 MiB tmpfs (root only): fill it with :func:`fill_disk` for a full disk."""
    where = tmp_path / "disk"
    where.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(where)], check=True)
    yield where
    subprocess.run(["umount", "-l", str(where)], check=False)


def fill_disk(mount: Path) -> Path:
    """Fill ``mount`` to the last byte; the filler file to delete when space should return."""
    filler = mount / "filler"
    subprocess.run(["dd", "if=/dev/zero", f"of={filler}", "bs=4k"], capture_output=True)
    return filler
