"""Where-am-I in a real browser, desktop and phone: the practice game, the team's
introduction and the main game say the phase, the team and "game k of n" in view (axe: no
serious violation on the study pages)."""

from __future__ import annotations

import pytest

from tests.bots.conftest import start_server, stop_server
from tests.browser.axe import assert_accessible
from tests.browser.test_outcomes import kind

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = start_server(
        tmp_path_factory.mktemp("where"),
        name="where",
        limit=20.0,
        time_scale=20.0,
        extra="admission: {min_viewport: null}",
    )
    yield s
    stop_server(s)


def where_line(page) -> str:
    line = page.locator("[data-where]")
    assert line.count() == 1
    box = line.bounding_box()
    width = page.viewport_size["width"]
    assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= width + 0.5
    return " ".join(line.inner_text().split())


def test_the_pages_say_where_the_participant_is(server, tab):
    tab.goto(f"{server.url}/study?PROLIFIC_PID=where-{tab.viewport_name}&STUDY_ID=s&SESSION_ID=x")
    tab.check('input[name="agree"]')
    tab.click("button[type=submit]")
    assert kind(tab) == "instructions"
    tab.click("button[type=submit]")
    tab.wait_for_selector("#play")
    assert where_line(tab) == "Practice · game 1 (at most 2)"
    tab.wait_for_selector("#result:not([hidden])", timeout=60_000)
    tab.click("#result-next")
    assert kind(tab) == "practice"
    tab.click('button[value="done"]')
    assert kind(tab) == "trust_survey"
    assert where_line(tab) == "Practice"
    tab.check('input[name="r1"][value="6"]')
    tab.check('input[name="r2"][value="4"]')
    tab.click("button[type=submit]")
    assert kind(tab) == "condition"
    team = tab.locator("[data-where]").get_attribute("data-team")
    assert team in ("Team A", "Team B")
    assert where_line(tab) == f"Main study · {team} (team 1 of 2)"
    assert_accessible(tab, f"condition intro ({tab.viewport_name})")
    tab.click("button[type=submit]")
    tab.wait_for_selector("#play")
    assert where_line(tab) == f"Main study · {team} (team 1 of 2) · game 1 of 1"
