"""Browser fixtures: one headless Debian chromium for tests/browser (never a downloaded one)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from tests.browser.languages import PAIRED
from tests.browser.viewports import VIEWPORTS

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


@pytest.fixture(scope="package")
def browser():
    # Package scope, not session: Playwright's sync API keeps an asyncio loop running while it
    # is open, and later tests (tests/live) call asyncio.run().
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1400, "height": 860})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.js_errors = errors
    yield page
    context.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


@pytest.fixture(params=list(VIEWPORTS))
def tab(browser, request):
    """A page at each of VIEWPORTS in turn (its name in ``viewport_name``), no JavaScript errors."""
    width, height = VIEWPORTS[request.param]
    context = browser.new_context(viewport={"width": width, "height": height})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.viewport_name = request.param
    yield page
    context.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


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


@pytest.fixture
def shots(tmp_path_factory):
    """Directory for screenshots (SARTRUST_SHOTS to keep them somewhere)."""
    where = os.environ.get("SARTRUST_SHOTS")
    if where:
        path = Path(where)
        path.mkdir(parents=True, exist_ok=True)
        return path
    return tmp_path_factory.mktemp("shots")
