"""Disconnect policies and the in-game attention question in a real browser, on a desktop (in
English) and a phone (in German).

A participant closes the tab during a game; past the phase's grace the server applies the
phase's policy (the test waits for the server's action in the database, whatever it takes):
practice finished by the robots at full autonomy or counted as a failure, the main game marked
invalid or the participation ended. What the participant meets when they come back, what is
stored (transitions, control inputs, outcomes) and what is exported say the same, in the
codes of every language. The game's
"are you still there?" question is answered by a click, logged with its latency (axe: no
serious violation on any of these pages)."""

from __future__ import annotations

import json
import time

import pytest

from app.live.policy import REASONS
from app.study.service import DISCONNECT_END
from tests.bots.conftest import start_server
from tests.browser.axe import assert_accessible
from tests.browser.conftest import csv_rows, export_study, watch_errors
from tests.browser.languages import Servers, said, speaks
from tests.browser.test_outcomes import kind
from tests.browser.viewports import VIEWPORTS

pytestmark = [pytest.mark.browser, pytest.mark.slow]

POLICIES = {
    "robots-end": ("robots", "end"),
    "failure-invalid": ("failure", "invalid"),
}
EXTRA = """\
admission: {{min_viewport: null}}
on_disconnect:
  practice: {{grace_seconds: 1, action: {practice}}}
  main: {{grace_seconds: 1, action: {main}}}
outcomes:
  timed_out: {{code: CAWAY9}}
attention_checks:
  in_game: {{enabled: true, at: [3], respond_within: 120, phases: [practice]}}
"""


@pytest.fixture(scope="module", params=list(POLICIES))
def servers(request, tmp_path_factory):
    practice, main = POLICIES[request.param]

    def start(language: str):
        s = start_server(
            tmp_path_factory.mktemp(f"{request.param}-{language}"), name=request.param,
            limit=60.0, time_scale=4.0, extra=EXTRA.format(practice=practice, main=main),
            language=language,
        )  # fmt: skip
        s.policies = (practice, main)
        return s

    s = Servers(start)
    yield s
    s.close()


def wait_for(check, what: str, limit: float = 90.0):
    """Poll the server's database until `check()` is truthy (the server acts in its own time;
    `limit` only bounds a broken run)."""
    end = time.monotonic() + limit
    while time.monotonic() < end:
        found = check()
        if found:
            return found
        time.sleep(0.1)
    raise AssertionError(f"the server did not {what} within {limit} s")


def games(server, code: str) -> list[tuple]:
    return server.sql(
        "select t.id, st.phase, t.status, t.status_reason from trials t join study_trials st "
        "on st.trial_id = t.id join study_participants p on p.id = st.participant_id "
        "where p.code = ? order by t.id",
        code,
    )


def open_game(tab) -> None:
    tab.wait_for_selector("#link-state[data-state=open]", timeout=30_000)


def rate_and_go(tab) -> None:
    for group in tab.evaluate(
        "() => [...new Set([...document.querySelectorAll('.scale input')].map(i => i.name))]"
    ):
        tab.check(f'input[name="{group}"][value="5"]')
    tab.click("button[type=submit]")


@pytest.mark.parametrize("viewport", list(VIEWPORTS))
def test_a_participant_who_leaves_each_game_meets_its_policy(
    server, browser, tmp_path, viewport, language
):
    practice, main = server.policies
    width, height = VIEWPORTS[viewport]
    context = browser.new_context(viewport={"width": width, "height": height})
    try:
        tab = watch_errors(context.new_page())
        tab.goto(f"{server.url}/study?PROLIFIC_PID=away-{viewport}&STUDY_ID=s&SESSION_ID=x")
        tab.check('input[name="agree"]')
        tab.click("button[type=submit]")
        assert kind(tab) == "instructions"
        code = tab.url.split("/")[4]
        tab.click("button[type=submit]")
        open_game(tab)
        # the attention question of the practice game: shown over the game, answered
        tab.wait_for_selector("#presence:not([hidden])", timeout=30_000)
        assert said(language, "Are you still there?") in tab.inner_text("#presence")
        speaks(tab, language, f"the attention question ({viewport})")
        assert_accessible(tab, f"the attention question ({viewport})")
        tab.click("#presence-yes")
        tab.wait_for_selector("#presence", state="hidden")
        answered = wait_for(
            lambda: server.sql(
                "select g.data from game_events g join study_trials st on st.trial_id = "
                "g.trial_id join study_participants p on p.id = st.participant_id where "
                "p.code = ? and g.kind = 'presence_answer'",
                code,
            ),
            "log the answer",
        )
        assert json.loads(answered[0][0])["index"] == 1
        assert not tab.js_errors
        tab.close()  # away: the game pauses, and past the grace its policy applies
        (first,) = wait_for(
            lambda: [g for g in games(server, code) if g[2] in ("ended", "invalid")],
            f"apply the practice policy {practice}",
        )
        trial_id = first[0]
        steps = server.sql(
            "select reason from trial_transitions where trial_id = ? order by id", trial_id
        )
        assert (REASONS[practice],) in steps
        controls = server.sql(
            "select kind, payload from trial_inputs where trial_id = ? and source = "
            "'controller' order by tick, position",
            trial_id,
        )
        if practice == "robots":
            assert [json.loads(p)["level"] for k, p in controls if k == "set_autonomy"] == [
                1.0,
                1.0,
            ]
        else:
            assert [k for k, _ in controls] == ["abandon"]
            assert server.sql("select reason from outcomes where trial_id = ?", trial_id) == [
                ("abandoned",)
            ]
        # back: the practice page, the trust survey, the team, its game; away again
        tab = watch_errors(context.new_page())
        tab.goto(f"{server.url}/p/{code}")
        assert kind(tab) == "practice"
        tab.click('button[value="done"]')
        assert kind(tab) == "trust_survey"
        rate_and_go(tab)
        assert kind(tab) == "condition"
        tab.click("button[type=submit]")
        open_game(tab)
        tab.close()
        second = wait_for(
            lambda: [g for g in games(server, code) if g[1] == "main" and g[2] == "invalid"],
            f"apply the main policy {main}",
        )
        assert second[0][3] == REASONS[main]
        tab = watch_errors(context.new_page())
        tab.goto(f"{server.url}/p/{code}")
        if main == "end":
            wait_for(
                lambda: server.sql(
                    "select outcome from study_participants where code = ? and outcome = "
                    "'timed_out'",
                    code,
                ),
                "end the participation",
            )
            assert kind(tab) == "outcome"
            assert tab.locator("[data-disconnected]").count() == 1
            assert tab.inner_text("[data-outcome-code]") == "CAWAY9"
            assert tab.inner_text("h1") == said(language, "Your session has ended")
            speaks(tab, language, f"the participation ended by a disconnect ({viewport})")
            assert tab.evaluate("document.documentElement.scrollWidth <= innerWidth")
            assert_accessible(tab, f"the participation ended by a disconnect ({viewport})")
            ((status, outcome),) = server.sql(
                "select status, outcome from study_participants where code = ?", code
            )
            assert (status, outcome) == ("dropped", "timed_out")
            reasons = server.sql(
                "select t.reason from study_transitions t join study_participants p on "
                "p.id = t.participant_id where p.code = ? order by t.id",
                code,
            )
            assert reasons[-1] == (DISCONNECT_END,)
        else:
            assert kind(tab) == "fluency"  # the game is over for them: on to the next page
            speaks(tab, language, f"the page after an invalid game ({viewport})")
        assert not tab.js_errors
        # the export says the same
        out = export_study(server, tmp_path / "out")
        mine = [r for r in csv_rows(out, "trials") if r["participant"] == code]
        assert [(r["phase"], r["status"], r["status_reason"]) for r in mine] == [
            ("practice", first[2], first[3]),
            ("main", "invalid", REASONS[main]),
        ]
        (me,) = [r for r in csv_rows(out, "participants") if r["participant"] == code]
        assert me["outcome"] == ("timed_out" if main == "end" else "")
        kinds = [r["kind"] for r in csv_rows(out, "game_events") if r["trial"] == str(trial_id)]
        assert kinds.count("presence_prompt") == 1 and kinds.count("presence_answer") == 1
    finally:
        context.close()
