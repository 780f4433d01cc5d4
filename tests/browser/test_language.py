"""A study in German, in a real browser on a desktop and a phone viewport: every page from
consent to debrief, the game page and its result screen, the robots' replies and the rules'
reasons are German (``<html lang="de">``, no English sentence left), axe reports no serious
violation, and what is stored and exported keeps its language-free codes (outcome, outcome
code, the answers' values, message types)."""

from __future__ import annotations

import re
import time

import pytest

from app.i18n import translate
from tests.bots.conftest import start_server, stop_server
from tests.browser.axe import assert_accessible
from tests.browser.conftest import exported_rows
from tests.browser.languages import speaks

pytestmark = [pytest.mark.browser, pytest.mark.slow]

#: a bound for a failing test only: each wait ends as soon as what it waits for happens
PATIENCE_MS = 120_000

FLOW = """\
language: de
completion: {code: DE1234}
demographics: {enabled: true}
admission: {min_viewport: null}
"""


@pytest.fixture(scope="module")
def flow_server(tmp_path_factory):
    """A German study whose games are short: 20 s of game time at 10x (they end by themselves)."""
    s = start_server(
        tmp_path_factory.mktemp("lang"), name="lang-de", limit=20.0, time_scale=10.0, extra=FLOW
    )
    yield s
    stop_server(s)


@pytest.fixture(scope="module")
def play_server(tmp_path_factory):
    """The same language with the paper's game in real time (a demo game to talk to robots)."""
    s = start_server(
        tmp_path_factory.mktemp("lang-play"), name="lang-de-play", limit=300.0,
        time_scale=1.0, extra="language: de\n",
    )  # fmt: skip
    yield s
    stop_server(s)


def german(page, where: str) -> str:
    """The page's visible text, checked to be German: its language and no English words."""
    return speaks(page, "de", where)


def kind(page) -> str | None:
    page.wait_for_load_state()
    if page.locator("#play").count():
        return "game"
    card = page.locator("[data-page-kind]")
    return card.get_attribute("data-page-kind") if card.count() else None


def check(page, seen: set[str], what: str) -> str:
    text = german(page, f"{what} ({page.viewport_name})")
    if what not in seen:  # axe once per kind of page and viewport
        assert_accessible(page, f"{what} in German ({page.viewport_name})")
        seen.add(what)
    assert page.evaluate("document.documentElement.scrollWidth <= innerWidth"), what
    return text


def play_to_the_end(page, seen: set[str]) -> None:
    page.wait_for_selector("#result:not([hidden])", timeout=PATIENCE_MS)
    title = page.inner_text("#result-title")
    assert title in ("Mission erfüllt", "Mission gescheitert", "Spiel abgebrochen"), title
    assert page.text_content(".result-kicker") == "Spiel vorbei"
    reason = page.inner_text("#result-reason")
    assert reason and reason in {
        translate("de", r)
        for r in (
            "The gas leak exploded before it was shut down.",
            "Time ran out before the mission was complete.",
            "Every building was searched, every injured victim is in the shelter and the "
            "gas leak is shut down.",
        )
    }, reason
    assert re.fullmatch(r"\d+ \(\d+ Status\?, \d+ Los!\)", page.inner_text("#result-commands"))
    assert page.inner_text("#result-next") == "Weiter"
    check(page, seen, "game")
    page.click("#result-next")


def past_the_check(page) -> None:
    """Wait while the admission check page measures the device and posts its report."""
    page.wait_for_selector(
        "[data-page-kind]:not([data-page-kind='admission'])", timeout=PATIENCE_MS
    )
    page.wait_for_load_state()


def rate(page, item: str, value: int) -> None:
    page.check(f'input[name="{item}"][value="{value}"]')


def test_a_participant_takes_part_in_german(flow_server, tab, tmp_path):
    server, page, seen = flow_server, tab, set()
    pid = f"de-{tab.viewport_name}"
    page.goto(f"{server.url}/study?PROLIFIC_PID={pid}&STUDY_ID=s&SESSION_ID=x")
    past_the_check(page)
    assert kind(page) == "consent"
    text = check(page, seen, "consent")
    assert "Wir laden Sie ein, an einer Forschungsstudie" in text
    assert page.title() == "Suche und Rettung mit Robotern — SARTrust"
    page.click("button[type=submit]")  # not agreed: refused, in German
    assert kind(page) == "consent"
    errors = page.inner_text(".study-errors")
    assert "Einwilligung — um fortzufahren, müssen Sie der Teilnahme zustimmen" in errors, errors
    page.check('input[name="agree"]')
    page.click("button[type=submit]")
    code = page.url.split("/")[4]

    assert kind(page) == "demographics"
    check(page, seen, "demographics")
    page.fill('input[name="age"]', "34")
    page.check('input[name="gender"][value="Female"]')  # shown "weiblich", stored "Female"
    assert (
        page.locator("label", has=page.locator('input[value="Female"]')).inner_text().strip()
        == "weiblich"
    )
    page.check('input[name="gaming"][value="Weekly"]')
    page.click("button[type=submit]")

    assert kind(page) == "instructions"
    assert "Sie spielen zuerst 1 bis 2 Übungsspiele" in check(page, seen, "instructions")
    page.click("button[type=submit]")

    assert kind(page) == "game"
    assert "Übung" in page.inner_text("[data-where]")
    play_to_the_end(page, seen)
    assert kind(page) == "practice"
    assert "Sie haben 1 Übungsspiel gespielt." in check(page, seen, "practice")
    page.click('button[value="done"]')

    assert kind(page) == "trust_survey"
    assert "Wie sehr akzeptieren Sie die Entscheidungen von R1?" in check(
        page, seen, "trust_survey"
    )
    rate(page, "r1", 8)
    rate(page, "r2", 3)
    page.click("button[type=submit]")

    for block in range(2):
        assert kind(page) == "condition"
        heading = page.inner_text("h1")
        assert re.fullmatch(r"Sie arbeiten jetzt mit Team [AB]", heading), heading
        check(page, seen, "condition")
        page.click("button[type=submit]")
        assert kind(page) == "game"
        assert re.search(r"Hauptstudie · Team [AB] \(Team \d von 2\) · Spiel 1 von 1",
                         page.inner_text("[data-where]"))  # fmt: skip
        play_to_the_end(page, seen)
        assert kind(page) == "fluency"
        check(page, seen, "fluency")
        rate(page, "easy", 7)
        page.click("button[type=submit]")  # incomplete: refused, each missing item named
        errors = page.inner_text(".study-errors")
        assert (
            "Die Roboter haben mir geholfen, die Aufgaben zu erledigen. — bitte beantworten"
            in errors
        )
        german(page, "fluency errors")
        for item, v in (("easy", 7), ("helpful", 6), ("trust", 5), ("member", 6), ("improve", 4)):
            rate(page, item, v + block)
        page.click("button[type=submit]")

    assert kind(page) == "preference"
    check(page, seen, "preference")
    page.check('input[name="preference"][value="Team B"]')
    page.click("button[type=submit]")
    assert kind(page) == "debrief"
    text = check(page, seen, "debrief")
    assert page.inner_text("h1") == "Vielen Dank!"
    assert page.inner_text(".completion-code") == "DE1234"
    assert "Bitte geben Sie diesen Code auf der Website ein" in text
    assert "Sie haben es als erstes gespielt" in page.inner_text("[data-team-key]")

    # stored and exported: the same codes as in English
    (row,) = server.sql(
        "select id, status, outcome, outcome_code from study_participants where code = ?", code
    )
    participant, status, outcome, outcome_code = row
    assert (status, outcome, outcome_code) == ("completed", "completed", "DE1234")
    answers = dict(
        server.sql("select item, value from survey_answers where participant_id = ?", participant)
    )
    assert answers["gender"] == "Female" and answers["gaming"] == "Weekly"
    assert answers["preference"] in ("baseline", "trust_preserved")
    rows = {r["prolific_pid"]: r for r in exported_rows(server, tmp_path / "out", "participants")}
    assert (rows[pid]["outcome"], rows[pid]["outcome_code"]) == ("completed", "DE1234")


def test_the_admission_check_speaks_german(play_server, tab):
    """The default rules: a laptop passes the check to the German consent page; a phone's
    window is too small for the game and it is screened out, in German."""
    page = tab
    page.goto(f"{play_server.url}/study?PROLIFIC_PID=adm-{tab.viewport_name}&STUDY_ID=s")
    past_the_check(page)
    if tab.viewport_name == "phone":
        assert (
            kind(page) == "outcome" and page.get_attribute("[data-rule]", "data-rule") == "viewport"
        )
        text = german(page, "screened out")
        assert "Leider können Sie an dieser Studie nicht teilnehmen" in text
        assert "Über Sie wurde nichts gespeichert." in text
        assert_accessible(page, "the screened-out page in German (phone)")
    else:
        assert kind(page) == "consent"
        german(page, "consent after the check")


def test_the_game_and_the_robots_speak_german(play_server, tab):
    page = tab
    page.goto(f"{play_server.url}/play?seed=7")
    page.wait_for_selector("#link-state[data-state='open']", timeout=PATIENCE_MS)
    page.wait_for_selector("#link-text:text-is('Läuft')", timeout=PATIENCE_MS)
    text = german(page, "game")
    for words in ("Legende", "Befehl an einen Roboter", "Nachrichten", "Verbleibende Zeit"):
        assert words in text, words
    assert page.get_attribute("#map", "aria-label").startswith("Karte. Gebäude 1: ")
    # a rule's reason, made on the server in English, shown in German: not at a building yet
    assert page.get_attribute("#btn-treat", "title") == translate(
        "de", "You must be at a building to do that (you are {where})."
    ).format(where="am Schutzraum")
    assert page.locator("#cmd-building option").first.inner_text() == "Gebäude 1"
    # Status? to R1: the question and R1's report, in German
    page.click("#btn-status")
    page.wait_for_selector("#log .msg-robot .who-r:text-is('R1')", timeout=PATIENCE_MS)
    human = page.locator("#log .msg-human .msg-text").first.inner_text()
    report = page.locator("#log .msg-robot .msg-text").first.inner_text()
    assert human == "Status?"
    assert report.startswith("Ich "), report
    assert page.locator("#log .msg-human .who-h").first.inner_text() == "Sie"
    assert page.inner_text("#cmd-feedback").startswith("Status? an R1")
    german(page, "game with messages")
    assert_accessible(page, f"the game in German ({page.viewport_name})")
    # stored: the message types are the codes of every language, the texts what was read
    deadline = time.monotonic() + PATIENCE_MS / 1000
    while True:
        stored = play_server.sql(
            "select type, text from relational_events where sender = 'R1' and type = 'report'"
        )
        if stored or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert report in {text for _, text in stored}, (report, stored)
    types = {t for (t,) in play_server.sql("select distinct type from relational_events")}
    assert types <= {"inquire", "instruct", "comply", "refuse", "report", "repair"}, types
