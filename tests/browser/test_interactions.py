"""Interaction data from a real browser, desktop and phone: blur, hide/show and a real resize
on a study page reach the database with the page, and a round-trip sample follows."""

from __future__ import annotations

import pytest

from tests.bots.conftest import start_server, stop_server
from tests.browser.test_outcomes import kind
from tests.browser.viewports import VIEWPORTS

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = start_server(
        tmp_path_factory.mktemp("interact"),
        name="interact",
        extra="admission: {min_viewport: null}",
    )
    yield s
    stop_server(s)


@pytest.mark.parametrize("viewport", list(VIEWPORTS))
def test_the_page_reports_its_interactions(server, browser, viewport):
    width, height = VIEWPORTS[viewport]
    context = browser.new_context(viewport={"width": width, "height": height})
    tab = context.new_page()
    try:
        tab.goto(f"{server.url}/study?PROLIFIC_PID=ia-{viewport}&STUDY_ID=s&SESSION_ID=x")
        tab.check('input[name="agree"]')
        tab.click("button[type=submit]")
        assert kind(tab) == "instructions"
        code = tab.url.split("/")[4]
        tab.wait_for_function("() => window.sartrustInteractions !== undefined")
        # the tab hidden and shown again (as the browser reports it), and a blur
        tab.evaluate(
            """() => {
              const set = (v) => Object.defineProperty(document, 'visibilityState',
                {configurable: true, get: () => v});
              window.dispatchEvent(new Event('blur'));
              set('hidden'); document.dispatchEvent(new Event('visibilitychange'));
              set('visible'); document.dispatchEvent(new Event('visibilitychange'));
            }"""
        )
        tab.set_viewport_size({"width": width - 100, "height": height - 50})  # a real resize
        tab.wait_for_function("() => window.sartrustInteractions.seen.resize > 0")
        tab.evaluate("window.sartrustInteractions.flush()")
        tab.evaluate("window.sartrustInteractions.flush()")  # carries the first's round trip
        wanted = {"load", "blur", "hidden", "visible", "resize", "rtt"}
        for _ in range(60):  # the hidden tab's beacon may land after the last flush
            rows = server.sql(
                "select e.kind, e.page, e.width from interaction_events e join "
                "study_participants p on p.id = e.participant_id where p.code = ? and "
                "e.kind != 'admission' order by e.id",  # the device check's, with the consent
                code,
            )
            kinds = [r[0] for r in rows]
            if wanted <= set(kinds):
                break
            tab.wait_for_timeout(500)
        for expected in ("load", "blur", "hidden", "visible", "resize", "rtt"):
            assert expected in kinds, (expected, kinds)
        assert all(r[1] == "instructions" for r in rows)
        assert (width - 100) in [r[2] for r in rows if r[0] == "resize"]
    finally:
        context.close()
