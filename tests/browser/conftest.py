"""Browser fixtures: one headless Debian chromium for tests/browser (never a downloaded one).

The helpers here are shared by every browser test (tests/console's and tests/study's too):
:func:`launched` (the browser), :func:`watch_errors` (a page's JavaScript errors),
:func:`checked_page` (a page that must end without any), :func:`console_server` (``sartrust
serve`` with an experimenter's account) and :func:`log_in`.
"""

from __future__ import annotations

import csv
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from app.data.db import make_engine
from app.data.export.run import export
from tests.bots.conftest import Server, start_server, stop_server
from tests.browser.languages import PAIRED
from tests.browser.viewports import VIEWPORTS
from tests.console.conftest import EMAIL, PASSWORD, add_account

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def chromium_path() -> str:
    path = os.environ.get("SARTRUST_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(path).exists():
        pytest.fail(
            "Debian's chromium is needed for the browser tests (apt-get install chromium); "
            "scripts/test.sh installs it when run as root"
        )
    return path


@contextmanager
def launched() -> Iterator[Any]:
    """Debian's chromium, headless, through Playwright's sync API (in this thread)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


def watch_errors(page: Any, errors: list[str] | None = None) -> Any:
    """``page``, its JavaScript errors kept in ``page.js_errors``: ``errors`` (default: a new
    list; another page's to keep both pages' errors in one)."""
    found: list[str] = [] if errors is None else errors
    page.on("pageerror", lambda e: found.append(str(e)))
    page.js_errors = found
    return page


@contextmanager
def checked_page(browser: Any, **context: Any) -> Iterator[Any]:
    """A page in a new context of ``browser`` (``context``: its options, e.g. ``viewport``);
    its JavaScript errors are in ``page.js_errors`` (:func:`watch_errors`) and there must be
    none when it closes."""
    ctx = browser.new_context(**context)
    page = watch_errors(ctx.new_page())
    errors = page.js_errors
    try:
        yield page
    finally:
        ctx.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


@contextmanager
def console_server(
    tmp: Path, *, name: str, db_url: str | None = None, **start: Any
) -> Iterator[Server]:
    """``sartrust serve`` (tests/bots' ``start_server``) on ``db_url`` (default: a new SQLite
    file) with the experimenter's account of tests/console (``EMAIL``/``PASSWORD``); stopped on
    leaving."""
    server = start_server(tmp, name=name, db_url=db_url, **start)
    try:
        add_account(server.database_url, EMAIL, PASSWORD)
        yield server
    finally:
        stop_server(server)


def export_study(server: Server, folder: Path) -> Path:
    """A fresh export of the server's database into `folder` (the files the experimenter gets)."""
    engine = make_engine(server.database_url)
    try:
        export(engine, folder)
    finally:
        engine.dispose()
    return folder


def csv_rows(folder: Path, table: str) -> list[dict[str, str]]:
    with open(folder / f"{table}.csv", newline="") as f:
        return list(csv.DictReader(f))


def exported_rows(server: Server, folder: Path, table: str) -> list[dict[str, str]]:
    """The rows of one table of a fresh export of the server's database into `folder`."""
    return csv_rows(export_study(server, folder), table)


def log_in(page: Any, base_url: str, email: str = EMAIL, password: str = PASSWORD) -> None:
    """Sign in to the console (by default as the experimenter of :func:`console_server`) from
    its login page, where ``page`` is already or is taken."""
    if "/login" not in page.url:
        page.goto(base_url + "/login")
    page.fill("input[name=email]", email)
    page.fill("input[name=password]", password)
    page.click("button[type=submit]")
    page.wait_for_url("**/console")


@pytest.fixture(scope="package")
def browser():
    # Package scope, not session: Playwright's sync API keeps an asyncio loop running while it
    # is open, and later tests (tests/live) call asyncio.run().
    with launched() as b:
        yield b


@pytest.fixture
def page(browser):
    with checked_page(browser, viewport={"width": 1400, "height": 860}) as page:
        yield page


@pytest.fixture(params=list(VIEWPORTS))
def tab(browser, request):
    """A page at each of VIEWPORTS in turn (its name in ``viewport_name``), no JavaScript errors."""
    width, height = VIEWPORTS[request.param]
    with checked_page(browser, viewport={"width": width, "height": height}) as page:
        page.viewport_name = request.param
        yield page


@pytest.fixture
def language(request) -> str:
    """The test's language: the one paired with its viewport (its ``viewport`` parameter or its
    ``tab``'s, tests/browser/languages.py); a test parametrised over ``language`` sets it."""
    params = request.node.callspec.params if hasattr(request.node, "callspec") else {}
    viewport = params.get("viewport", params.get("tab"))
    if viewport is None:
        pytest.fail(f"{request.node.name} has no viewport to pair a language with")
    return PAIRED[viewport]


@pytest.fixture
def server(servers, language):
    """The module's study server in the test's language (its module's ``servers`` fixture: a
    `tests.browser.languages.Servers`)."""
    return servers[language]
