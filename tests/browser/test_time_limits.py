"""A page's time limit and the session's in a real browser, on a desktop (in English) and a
phone (in German): the countdown is shown in the study's language (axe: no serious violation),
and when it runs out the browser asks again and the server ends the session with outcome
timed_out, the limit named in the log and the outcome exported."""

from __future__ import annotations

import pytest

from tests.browser.axe import assert_accessible
from tests.browser.languages import said, speaks, study_servers
from tests.browser.test_outcomes import exported, kind
from tests.browser.viewports import VIEWPORTS

pytestmark = [pytest.mark.browser, pytest.mark.slow]

# 3 s on the instructions (the test waits for the end, however slow the machine)
EXTRA = "time_limits: {pages: {instructions: 0.05}}\nadmission: {min_viewport: null}\n"
# 6 s for the whole participation (time to reach the instructions on a busy machine), no page limit
SESSION = "time_limits: {session_minutes: 0.1}\nadmission: {min_viewport: null}\n"


@pytest.fixture(scope="module")
def servers(tmp_path_factory):
    with study_servers(tmp_path_factory, "limits", extra=EXTRA) as s:
        yield s


@pytest.fixture(scope="module")
def session_servers(tmp_path_factory):
    with study_servers(tmp_path_factory, "session", extra=SESSION) as s:
        yield s


def _instructions(tab, server, pid: str, language: str, limit: str = "page") -> str:
    tab.goto(f"{server.url}/study?PROLIFIC_PID={pid}&STUDY_ID=s&SESSION_ID=x")
    tab.check('input[name="agree"]')
    tab.click("button[type=submit]")
    assert kind(tab) == "instructions"
    box = tab.locator("[data-countdown]")
    assert box.get_attribute("data-countdown-kind") == limit
    words = "Time left on this page" if limit == "page" else "Time left for the whole study"
    assert said(language, words) in box.inner_text()
    return tab.url.split("/")[4]


def _ended(tab, server, tmp_path, code: str, pid: str, language: str) -> str:
    """The session ended on the timed-out page, stored and exported so; the logged reason."""
    tab.wait_for_selector('[data-outcome="timed_out"]', timeout=60_000)
    assert tab.inner_text("h1") == said(language, "Your session has ended")
    speaks(tab, language, f"timed out ({language})")
    ((status, outcome),) = server.sql(
        "select status, outcome from study_participants where code = ?", code
    )
    assert (status, outcome) == ("dropped", "timed_out")
    assert exported(server, tmp_path, pid) == ("timed_out", "")
    (reason,) = server.sql(
        "select t.reason from study_transitions t join study_participants p "
        "on p.id = t.participant_id where p.code = ? order by t.id desc limit 1",
        code,
    )[0]
    return reason


@pytest.mark.parametrize("viewport", list(VIEWPORTS))
def test_the_countdown_page_is_accessible(server, browser, viewport, language):
    width, height = VIEWPORTS[viewport]
    context = browser.new_context(viewport={"width": width, "height": height})
    # without its script the countdown stands still: axe sees the page as it is drawn
    context.route("**/js/countdown.js", lambda route: route.abort())
    tab = context.new_page()
    try:
        _instructions(tab, server, f"axe-{viewport}", language)
        speaks(tab, language, f"instructions with a countdown ({language})")
        assert tab.evaluate("document.documentElement.scrollWidth <= innerWidth")
        assert_accessible(tab, f"instructions with a countdown ({viewport})")
    finally:
        context.close()


@pytest.mark.parametrize("viewport", list(VIEWPORTS))
def test_the_countdown_runs_out_and_the_session_ends(server, browser, viewport, language, tmp_path):
    width, height = VIEWPORTS[viewport]
    context = browser.new_context(viewport={"width": width, "height": height})
    tab = context.new_page()
    try:
        code = _instructions(tab, server, f"lim-{viewport}", language)
        reason = _ended(tab, server, tmp_path, code, f"lim-{viewport}", language)
        assert reason == "timed out: instructions page limit 0.05 min"
    finally:
        context.close()


@pytest.mark.parametrize("viewport", list(VIEWPORTS))
def test_the_session_limit_ends_the_participation(
    session_servers, browser, viewport, language, tmp_path
):
    server = session_servers[language]
    width, height = VIEWPORTS[viewport]
    context = browser.new_context(viewport={"width": width, "height": height})
    tab = context.new_page()
    try:
        code = _instructions(tab, server, f"ses-{viewport}", language, limit="session")
        reason = _ended(tab, server, tmp_path, code, f"ses-{viewport}", language)
        assert reason == "timed out: session limit 0.1 min"
    finally:
        context.close()
