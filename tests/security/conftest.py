"""An app with chosen client limits, through TestClient (SQLite; limits do not touch the DB)."""

from __future__ import annotations

import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from starlette.testclient import TestClient

from app.web.limits import ClientLimits
from tests.conftest import app_settings
from tests.live.conftest import query  # noqa: F401


@pytest.fixture
def db_url(migrated_sqlite_url) -> str:
    """A migrated SQLite file (``tests/conftest.py``)."""
    return migrated_sqlite_url


@pytest.fixture
def make_app(db_url, start_app) -> Callable[..., Any]:
    """``make_app(limits={...}, live={...}, **settings)``: a started app (``app_settings`` of
    ``tests/conftest.py``); ``client(app, address)``."""

    def make(limits: dict | None = None, live: dict | None = None, **settings: Any) -> Any:
        limited = ClientLimits(**(limits or {}))
        return start_app(app_settings(db_url, live, limits=limited, **settings)).app

    return make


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
