"""The study's analysis report opened from the console in Debian's chromium.

A simulated study (``sartrust simulate``, four participants) on a real server: the report link
of the console's study list makes the report and opens it; every figure is an image that loaded
(its natural size is not zero) and has a text alternative; each figure's SVG, PDF and PNG links
answer with that file; axe finds nothing serious on the page.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.bots.conftest import start_server, stop_server
from tests.browser.axe import assert_accessible
from tests.browser.conftest import CHROMIUM_ARGS, chromium_path
from tests.console.test_replay import SHORT

pytestmark = [pytest.mark.browser, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
EMAIL, PASSWORD = "lead@lab.example", "a browser test password"
TYPES = {"svg": "image/svg+xml", "pdf": "application/pdf", "png": "image/png"}


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def server(tmp_path):
    url = f"sqlite:///{tmp_path / 'report.sqlite'}"
    path = tmp_path / "short.yaml"
    path.write_text(SHORT)
    subprocess.run(
        [sys.executable, "-m", "app.cli", "simulate", "--participants", "4", "--seed", "2",
         "--protocol", str(path), "--db", url],
        check=True, cwd=REPO, capture_output=True, timeout=900,
    )  # fmt: skip
    server = start_server(tmp_path, name="report-browser", db_url=url)
    subprocess.run(
        [sys.executable, "-m", "app.cli", "admin", "--db", url, "add", EMAIL, "--password-stdin"],
        input=PASSWORD + "\n", text=True, check=True, cwd=REPO, capture_output=True,
    )  # fmt: skip
    yield server
    stop_server(server)


def test_the_reports_figures_render_and_it_is_accessible(browser, server):
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(server.url + "/login")
    page.fill("input[name=email]", EMAIL)
    page.fill("input[name=password]", PASSWORD)
    page.click("button[type=submit]")
    page.wait_for_url("**/console")

    # the study list's report link: the job runs, then the report opens
    page.click('a[data-report][data-job-study="replayshort"]')
    page.wait_for_url("**/console/data-jobs/*/result", timeout=300_000)
    page.wait_for_load_state("load")
    assert "SARTrust analysis" in page.content()

    images = page.eval_on_selector_all(
        "img",
        "els => els.map(e => ({alt: e.alt, complete: e.complete,"
        " w: e.naturalWidth, h: e.naturalHeight}))",
    )
    assert len(images) >= 3, images
    for image in images:
        assert image["complete"] and image["w"] > 0 and image["h"] > 0, image
        assert image["alt"].strip(), image
    svgs = page.eval_on_selector_all(
        "svg",
        "els => els.map(e => { const r = e.getBoundingClientRect(); return [r.width, r.height]; })",
    )
    assert all(w > 0 and h > 0 for w, h in svgs), svgs

    # each figure's files, as the links name them
    links = page.eval_on_selector_all("a[href*='figures/']", "els => els.map(e => e.href)")
    assert len(links) == 3 * len(images), links
    for href in links:
        answer = page.request.get(href)
        assert answer.status == 200, (href, answer.status)
        assert answer.headers["content-type"].startswith(TYPES[href.rsplit(".", 1)[1]]), href
        assert len(answer.body()) > 100, href

    assert_accessible(page, "the study's report")
    context.close()
    assert not errors, errors
