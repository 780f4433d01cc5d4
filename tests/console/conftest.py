"""Fixtures for the console: an app on a temporary SQLite file (TestClient), accounts, logins."""

from __future__ import annotations

import contextlib
import functools
import io
import re
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import create_engine, text
from starlette.testclient import TestClient

from app.console import accounts
from app.data.db import make_engine, session_factory, upgrade
from tests.conftest import app_settings

REPO = Path(__file__).resolve().parents[2]
EMAIL = "lead@lab.example"
PASSWORD = "correct horse battery"
CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')


@pytest.fixture
def db_url(migrated_sqlite_url) -> str:
    """A migrated SQLite file (``tests/conftest.py``)."""
    return migrated_sqlite_url


def cli(*args: str, stdin: str | None = None) -> str:
    """``sartrust *args`` in a process of its own, as a lab runs it; what it printed (it must
    succeed)."""
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", *args],
        input=stdin, text=True, cwd=REPO, capture_output=True, timeout=900, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return done.stdout


def cli_here(*args: str, stdin: str = "") -> str:
    """``sartrust *args`` through its entry point (``app.cli.main``) in this process, ``stdin``
    its standard input; what it printed (it must succeed). For set-ups that need a command's
    effect, not its process (a process of its own costs about 1 s of CPU for its imports);
    :func:`cli` runs it as a lab does."""
    from app.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out), _stdin(io.StringIO(stdin)):
        code = main(list(args))
    assert code == 0, out.getvalue()
    return out.getvalue()


@contextlib.contextmanager
def _stdin(stream: io.StringIO) -> Iterator[None]:
    before = sys.stdin
    sys.stdin = stream
    try:
        yield
    finally:
        sys.stdin = before


def simulated_study(tmp: Path, name: str, *, participants: int, seed: int) -> str:
    """The URL of a new SQLite file in ``tmp`` with the study of the short protocol (``SHORT``
    of test_replay) for ``participants`` synthetic participants (`sartrust simulate`)."""
    from tests.console.test_replay import SHORT

    url = f"sqlite:///{tmp / f'{name}.sqlite'}"
    protocol = tmp / f"{name}.yaml"
    protocol.write_text(SHORT)
    cli("simulate", "--participants", str(participants), "--seed", str(seed),
        "--protocol", str(protocol), "--db", url)  # fmt: skip
    return url


def add_account(db_url: str, email: str = EMAIL, password: str = PASSWORD) -> None:
    upgrade(db_url)
    engine = make_engine(db_url)
    try:
        with session_factory(engine).begin() as s:
            accounts.add_account(s, email=email, password=password)
    finally:
        engine.dispose()


@pytest.fixture
def make_client(db_url, start_app) -> Callable[..., TestClient]:
    """``make_client(live={...}, **settings)``: a started app on ``db_url`` (``app_settings``
    of ``tests/conftest.py``, with metrics)."""
    return lambda **settings: start_app(app_settings(db_url, metrics_enabled=True, **settings))


@pytest.fixture
def client(make_client, db_url) -> TestClient:
    add_account(db_url)
    return make_client()


def csrf_of(html: str) -> str:
    found = CSRF.search(html)
    assert found, "no csrf_token in the page"
    return found.group(1)


def login(client: TestClient, email: str = EMAIL, password: str = PASSWORD):
    page = client.get("/login")
    assert page.status_code == 200
    return client.post(
        "/login",
        data={"email": email, "password": password, "csrf_token": csrf_of(page.text)},
        follow_redirects=False,
    )


@pytest.fixture
def logged_in(client) -> TestClient:
    response = login(client)
    assert response.status_code == 303, response.text
    return client


def session_csrf(client: TestClient) -> str:
    """The CSRF token of the logged-in session (from a console page)."""
    return csrf_of(client.get("/console").text)


def sql(db_url: str, query: str, **params: Any) -> list[tuple]:
    """``query`` on ``db_url``, in a transaction of an engine of its own: its rows (none for a
    statement that returns none)."""
    engine = create_engine(db_url)
    try:
        with engine.begin() as conn:
            result = conn.execute(text(query), params)
            return [tuple(r) for r in result] if result.returns_rows else []
    finally:
        engine.dispose()


@pytest.fixture
def query(db_url) -> Callable[..., list[tuple]]:
    """``query(sql, **params)``: :func:`sql` on ``db_url``."""
    return functools.partial(sql, db_url)


@pytest.fixture(scope="module")
def browser():
    """Debian's chromium for one module's browser tests (tests/browser/conftest.py). Module
    scope: Playwright's sync API keeps an asyncio loop running while it is open, and other
    console tests call asyncio.run()."""
    from tests.browser.conftest import launched

    with launched() as b:
        yield b


@pytest.fixture
def open_page(browser) -> Iterator[Callable[..., Any]]:
    """``open_page(**context_options)``: a page of a new browser context, closed after the test,
    which fails if the page had JavaScript errors (``checked_page`` of tests/browser)."""
    from tests.browser.conftest import checked_page

    with ExitStack() as stack:
        yield lambda **context: stack.enter_context(checked_page(browser, **context))
