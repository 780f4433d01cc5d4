"""The participant flow in a real browser: consent to debrief on a short protocol.

Debian's chromium (Playwright) against `sartrust serve` in a subprocess. The trials are short
(20 s of game time at 10x) and end by themselves; the browser clicks through every page as a
participant would, tries the back button, submits an incomplete questionnaire, and finishes on
the debrief page with the completion code. Then the database is checked.
"""

from __future__ import annotations

import threading

import pytest

from tests.bots.conftest import start_server, stop_server
from tests.browser.conftest import checked_page, launched

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture
def server(tmp_path):
    s = start_server(
        tmp_path,
        name="browser",
        limit=20.0,
        time_scale=10.0,
        extra="completion: {code: ABC123, redirect_url: 'https://example.org/done?cc={code}'}",
    )
    yield s
    stop_server(s)


def in_browser(test) -> None:
    """Run `test(page)` with its own chromium, in a thread of its own: Playwright's sync API
    must not share a thread with another Playwright (tests/browser keeps one per session)."""
    failure: list[BaseException] = []

    def body() -> None:
        try:
            with (
                launched() as browser,
                checked_page(browser, viewport={"width": 1400, "height": 860}) as page,
            ):
                test(page)
        except BaseException as exc:
            failure.append(exc)

    thread = threading.Thread(target=body, name="study-browser")
    thread.start()
    thread.join(timeout=300)
    assert not thread.is_alive(), "the browser test did not finish"
    if failure:
        raise failure[0]


def kind(page) -> str | None:
    card = page.locator("[data-page-kind]")
    return card.get_attribute("data-page-kind") if card.count() else None


def finish_trial(page) -> None:
    page.wait_for_selector("#result:not([hidden])", timeout=30_000)
    page.click("#result-next")
    page.wait_for_load_state()


def rate(page, item: str, value: int) -> None:
    page.check(f'input[name="{item}"][value="{value}"]')


def click_through(server, page) -> None:
    page.goto(f"{server.url}/study?PROLIFIC_PID=browser1&STUDY_ID=s&SESSION_ID=x")
    page.wait_for_selector('[data-page-kind="consent"]')  # past the device check
    consent_url = page.url
    page.click("button[type=submit]")  # without agreeing: refused, still on consent
    assert kind(page) == "consent" and "agree" in page.inner_text(".study-errors")
    page.check('input[name="agree"]')
    page.click("button[type=submit]")
    assert kind(page) == "instructions"
    page.goto(consent_url)  # the consent page is over: the server sends the browser back here
    assert kind(page) == "instructions"
    page.go_back()
    page.go_back()  # the refused consent form: resubmitting it is refused, with a way back
    if kind(page) == "message":
        page.click("[data-continue]")
    page.goto(consent_url)
    assert kind(page) == "instructions"
    page.click("button[type=submit]")

    finish_trial(page)  # practice trial 1
    assert kind(page) == "practice"
    page.click('button[value="done"]')
    assert kind(page) == "trust_survey"
    rate(page, "r1", 8)
    rate(page, "r2", 3)
    page.click("button[type=submit]")

    for block in range(2):
        assert kind(page) == "condition"
        label = page.inner_text("h1")
        assert "Team A" in label or "Team B" in label
        page.click("button[type=submit]")
        finish_trial(page)
        assert kind(page) == "fluency"
        rate(page, "easy", 7)
        page.click("button[type=submit]")  # incomplete: refused with the missing items
        assert kind(page) == "fluency"
        errors = page.inner_text(".study-errors")
        assert "The robots were helpful in completing the tasks. — required" in errors
        assert page.locator('[data-error-for="helpful"]').count() == 1
        for item, v in (("easy", 7), ("helpful", 6), ("trust", 5), ("member", 6), ("improve", 4)):
            rate(page, item, v + block)
        page.click("button[type=submit]")

    assert kind(page) == "preference"
    page.check('input[name="preference"][value="Team B"]')
    page.click("button[type=submit]")
    assert kind(page) == "debrief"
    assert page.inner_text(".completion-code") == "ABC123"
    assert page.get_attribute("[data-redirect]", "href") == "https://example.org/done?cc=ABC123"


def test_a_participant_clicks_from_consent_to_debrief(server):
    in_browser(lambda page: click_through(server, page))
    (row,) = server.sql(
        "select id, status, position, json_extract(reported_trust, '$.R1') from study_participants"
    )
    pid, status, _, r1 = row
    assert status == "completed" and r1 == 0.8
    assert server.sql("select outcome, outcome_code from study_participants") == [
        ("completed", "ABC123")
    ]
    items = dict(
        server.sql(
            "select item, count(*) from survey_answers where participant_id=? group by item", pid
        )
    )
    assert items["easy"] == 2 and items["preference"] == 1 and items["r1"] == 1
    phases = server.sql("select phase, count(*) from study_trials group by phase order by phase")
    assert phases == [("main", 2), ("practice", 1)]
