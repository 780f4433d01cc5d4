"""The study's analysis report opened from the console in Debian's chromium.

A simulated study (``sartrust simulate``, four participants) on a real server: the report link
of the console's study list makes the report and opens it; every figure is an image that loaded
(its natural size is not zero) and has a text alternative; each figure's SVG, PDF and PNG links
answer with that file; axe finds nothing serious on the page.
"""

from __future__ import annotations

import pytest

from tests.browser.axe import assert_accessible
from tests.browser.conftest import console_server, log_in
from tests.console.conftest import simulated_study

pytestmark = [pytest.mark.browser, pytest.mark.slow]

TYPES = {"svg": "image/svg+xml", "pdf": "application/pdf", "png": "image/png"}


@pytest.fixture
def server(tmp_path):
    url = simulated_study(tmp_path, "report", participants=4, seed=2)
    with console_server(tmp_path, name="report-browser", db_url=url) as server:
        yield server


def test_the_reports_figures_render_and_it_is_accessible(open_page, server):
    page = open_page(viewport={"width": 1280, "height": 900})
    log_in(page, server.url)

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
