"""Outcomes in a real browser, on a desktop (in English) and a phone viewport (in German):
withdrawn, timed out, failed attention and a study that is full each end on their own page with their own code,
redirect and words in the study's language (axe: no serious violation), and what is stored and
exported says the same, in the same language-free codes (each test on its own)."""

from __future__ import annotations

import pytest

from app.data.db import make_engine
from app.study.protocol.outcomes import Outcome
from tests.browser.axe import assert_accessible
from tests.browser.conftest import exported_rows, log_in
from tests.browser.languages import said, speaks, study_servers
from tests.console.conftest import add_account

pytestmark = [pytest.mark.browser, pytest.mark.slow]

EXTRA = """\
admission: {min_viewport: null}
attention_checks:
  enabled: true
  on_exclusion: end
  items: [{id: att1, text: "To show that you are reading carefully, please answer 7 here.", expected: 7, after: instructions}]
outcomes:
  withdrawn: {code: CWDRAW1, redirect_url: 'https://example.org/done?cc={code}&p={PROLIFIC_PID}'}
  timed_out: {action: return}
  failed_attention: {code: CATTN22, action: review}
  study_full: {code: CFULL5, action: return}
"""


@pytest.fixture(scope="module")
def servers(tmp_path_factory):
    with study_servers(tmp_path_factory, "outcomes", extra=EXTRA) as s:
        yield s


def kind(page) -> str | None:
    page.wait_for_load_state()
    card = page.locator("[data-page-kind]")
    return card.get_attribute("data-page-kind") if card.count() else None


def enter(page, server, pid: str) -> str:
    page.goto(f"{server.url}/study?PROLIFIC_PID={pid}&STUDY_ID=s&SESSION_ID=x")
    page.check('input[name="agree"]')
    page.click("button[type=submit]")
    assert kind(page) == "instructions"
    return page.url.split("/")[4]


def arrive(page, server, pid: str) -> str | None:
    """A newcomer opens the study link: the kind of the page they end on, past the device
    check (the consent page, or an outcome page when they are turned away)."""
    page.goto(f"{server.url}/study?PROLIFIC_PID={pid}&STUDY_ID=s&SESSION_ID=x")
    page.wait_for_selector('input[name="agree"], [data-outcome]')
    return kind(page)


def check_outcome_page(page, name: str, language: str) -> None:
    assert page.locator(f'[data-outcome="{name}"]').count() == 1
    speaks(page, language, f"{name} ({page.viewport_name})")
    assert page.evaluate("document.documentElement.scrollWidth <= innerWidth"), name
    assert_accessible(page, f"{name} ({page.viewport_name})")


def execute(server, statement: str, **values: object) -> None:
    """One write to the server's database, committed (the server reads it as any other)."""
    from sqlalchemy import text

    engine = make_engine(server.database_url)
    try:
        with engine.begin() as con:
            con.execute(text(statement), values)
    finally:
        engine.dispose()


def backdate(server, code: str, *, hours: float) -> None:
    """Make the participant's last move `hours` ago (in the server's database)."""
    from datetime import UTC, datetime, timedelta

    from sqlalchemy import update

    from app.data.db import session_factory
    from app.data.study_models import StudyParticipant

    engine = make_engine(server.database_url)
    try:
        with session_factory(engine).begin() as s:
            s.execute(
                update(StudyParticipant)
                .where(StudyParticipant.code == code)
                .values(updated_at=datetime.now(UTC) - timedelta(hours=hours))
            )
    finally:
        engine.dispose()


def exported(server, tmp_path, pid: str) -> tuple[str, str]:
    """The participant's outcome and code in a fresh export of the server's database."""
    rows = exported_rows(server, tmp_path / "out", "participants")
    return {r["prolific_pid"]: (r["outcome"], r["outcome_code"]) for r in rows}[pid]


def stored(server, code: str) -> tuple:
    (row,) = server.sql(
        "select status, outcome, outcome_code from study_participants where code = ?", code
    )
    return row


def instructions(action: str, *, code: bool, language: str) -> str:
    """What an outcome of `action` tells the participant to do, in `language`."""
    return said(language, Outcome(action=action).instructions(code))


def test_withdrawn(server, tab, tmp_path, language):
    pid = f"wd-{tab.viewport_name}"
    code = enter(tab, server, pid)
    tab.click("[data-withdraw]")
    assert kind(tab) == "withdraw"
    tab.click("[data-withdraw-confirm]")
    assert kind(tab) == "outcome"
    check_outcome_page(tab, "withdrawn", language)
    assert tab.inner_text("[data-outcome-code]") == "CWDRAW1"
    assert (
        tab.get_attribute("[data-redirect]", "href")
        == f"https://example.org/done?cc=CWDRAW1&p={pid}"
    )
    assert tab.inner_text("[data-outcome-instructions]") == instructions(
        "return", code=True, language=language
    )
    # stored and exported in the codes of every language (the phone's run: a German study)
    assert stored(server, code) == ("withdrawn", "withdrawn", "CWDRAW1")
    assert exported(server, tmp_path, pid) == ("withdrawn", "CWDRAW1")
    tab.go_back()  # no way back into the study
    tab.reload()
    assert kind(tab) == "outcome"


def test_timed_out(server, tab, tmp_path, language):
    pid = f"to-{tab.viewport_name}"
    code = enter(tab, server, pid)
    # the participant's last move was two hours ago (main.dropout_after_minutes: 60)
    backdate(server, code, hours=2)
    tab.reload()
    assert kind(tab) == "outcome"
    check_outcome_page(tab, "timed_out", language)
    assert tab.inner_text("h1") == said(language, "Your session has ended")
    assert tab.locator("[data-outcome-code]").count() == 0  # no code: return the submission
    assert tab.inner_text("[data-outcome-instructions]") == instructions(
        "return", code=False, language=language
    )
    assert stored(server, code) == ("dropped", "timed_out", None)
    assert exported(server, tmp_path, pid) == ("timed_out", "")


def test_failed_attention(server, tab, tmp_path, language):
    pid = f"fa-{tab.viewport_name}"
    code = enter(tab, server, pid)
    tab.click("button[type=submit]")
    assert kind(tab) == "attention"
    tab.check('input[name="att1"][value="2"]')
    tab.click("button[type=submit]")
    assert kind(tab) == "debrief"
    check_outcome_page(tab, "failed_attention", language)
    assert tab.inner_text("[data-outcome-code]") == "CATTN22"
    assert tab.inner_text("[data-outcome-instructions]") == instructions(
        "review", code=True, language=language
    )
    assert stored(server, code) == ("excluded", "failed_attention", "CATTN22")
    assert exported(server, tmp_path, pid) == ("failed_attention", "CATTN22")


def set_target(browser, server, target: str) -> None:
    """The experimenter sets the study's target of completers on its console page ("" clears
    it), as a lab does once enough people have completed."""
    ((study_id,),) = server.sql("select id from studies where name = 'outcomes'")
    context = browser.new_context()
    try:
        page = context.new_page()
        log_in(page, server.url)
        page.goto(f"{server.url}/console/studies/{study_id}")
        form = page.locator(f'form[action="/console/studies/{study_id}/target"]')
        form.locator("input[name=target_completers]").fill(target)
        form.locator("input[name=reason]").fill("enough completers")
        form.locator("button[type=submit]").click()
        page.wait_for_load_state()
        shown = page.inner_text('[data-count="target"] b')
        assert shown == (target or "—"), shown
    finally:
        context.close()


def test_study_full(server, browser, tab, tmp_path, language):
    """A study with its target of completers reached turns a newcomer away on the study_full
    page (its code, "return" instructions), counts the visit and stores no participant."""
    first, pid = f"sf0-{tab.viewport_name}", f"sf1-{tab.viewport_name}"
    code = enter(tab, server, first)
    execute(server, "update study_participants set status = 'completed' where code = :c", c=code)
    ((done,),) = server.sql(
        "select count(*) from study_participants where study = 'outcomes' and status = 'completed'"
    )
    add_account(server.database_url)
    set_target(browser, server, str(done))
    try:
        assert arrive(tab, server, pid) == "outcome"
        check_outcome_page(tab, "study_full", language)
        assert tab.inner_text("[data-outcome-code]") == "CFULL5"
        assert tab.inner_text("[data-outcome-instructions]") == instructions(
            "return", code=True, language=language
        )
        assert ("study_full", "target of completers reached") in server.sql(
            "select outcome, reason from visitor_outcomes"
        )
        assert server.sql(
            "select count(*) from study_participants where prolific_pid = ?", pid
        ) == [(0,)]
        rows = exported_rows(server, tmp_path / "out", "visitor_outcomes")
        assert ("study_full", "outcomes") in [(r["outcome"], r["study"]) for r in rows]
    finally:  # the module's other tests need newcomers admitted again
        set_target(browser, server, "")
