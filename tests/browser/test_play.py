"""A whole trial in a real browser against the real server.

Starts `sartrust serve` (uvicorn, in a subprocess, its own SQLite file), opens `/play?seed=N`
in Debian's chromium and plays by clicking and typing: Status? and Go! to the robots (their
replies appear in the message log), a refresh that resumes the trial, a walk to a building and
its search. Then it reads the database and checks that what the page did is there: the inputs
with their ticks, the relational events of the commands and replies, the human's moves. A
second trial, in fast game time, runs to its end and its result screen, checked against the
database's outcome.

The game runs on the server's clock whatever the browser does, so nothing here assumes how
fast the page or the machine is: the played trial runs in real time (game time = wall time,
five minutes, as for a participant), every step waits for what it expects to see, the walk's
"moving" state is recorded as it happens (not sampled), and the result screen's command count
is compared with what the database holds, however many keys landed before the end.
"""

from __future__ import annotations

import json
import sqlite3
import time

import pytest

from tests.live.server_process import ServerProcess

pytestmark = [pytest.mark.browser, pytest.mark.slow]

SEED = 7
#: a bound for a failing test only: every wait below ends as soon as what it waits for happens
PATIENCE_MS = 120_000


@pytest.fixture
def serve(tmp_path):
    """``serve(time_scale)``: a started server on its own SQLite file."""
    started: list[ServerProcess] = []

    def start(time_scale: float) -> dict:
        db = tmp_path / f"trial-{len(started)}.sqlite"
        log = tmp_path / f"server-{len(started)}.log"
        server = ServerProcess(f"sqlite:///{db}", log, "--time-scale", str(time_scale)).start()
        started.append(server)
        return {"base": server.base, "db": db, "log": log}

    yield start
    for server in started:
        server.stop()


def rows(db, query: str, *params, at_least: int = 0) -> list[tuple]:
    """The rows of ``query`` once there are ``at_least`` of them (the writer commits on its own
    schedule)."""
    deadline = time.monotonic() + PATIENCE_MS / 1000
    while True:
        con = sqlite3.connect(db)
        try:
            found = con.execute(query, params).fetchall()
        finally:
            con.close()
        if len(found) >= at_least or time.monotonic() > deadline:
            return found
        time.sleep(0.05)


def view(page, expr: str):
    return page.evaluate(f"() => {{ const v = window.sartrust.view; return {expr}; }}")


def n_log(page) -> int:
    return page.locator("#log .msg:not(.msg-pending)").count()


def test_play_a_trial_in_the_browser(page, serve, shots):
    server = serve(1)
    page.set_default_timeout(PATIENCE_MS)
    page.goto(f"{server['base']}/play?seed={SEED}")
    page.wait_for_selector("#link-state[data-state=open]")
    page.wait_for_selector("#move-buttons button[data-target='1']")
    token = page.get_attribute("#play", "data-trial-token")
    assert page.url.endswith(f"/play/{token}")
    page.screenshot(path=str(shots / "play-1-start.png"))

    # Status? to R1 (click): the question and R1's report appear in the log
    page.select_option("#cmd-robot", "R1")
    page.click("#btn-status")
    page.wait_for_selector("#log .msg-robot .who-r:text-is('R1')")
    report = page.locator("#log .msg-robot").first.inner_text()
    assert "I'm" in report or "I am" in report

    # Go! R2 to a building (click): R2 answers (complies, refuses or repairs)
    target = view(page, "v.buildings.find((b) => !b.fire).id")
    page.select_option("#cmd-robot", "R2")
    page.select_option("#cmd-building", str(target))
    page.click("#btn-go")
    page.wait_for_selector("#log .msg-robot .who-r:text-is('R2')")

    # Status? to R2 from the keyboard (Q, with R2 selected)
    before = n_log(page)
    page.keyboard.press("q")
    page.wait_for_function(
        f"() => document.querySelectorAll('#log .msg:not(.msg-pending)').length >= {before + 2}"
    )
    page.screenshot(path=str(shots / "play-2-commands.png"))

    # a refresh resumes the same trial with its full state: the log is back, seq goes on
    logged = n_log(page)
    page.reload()
    page.wait_for_selector("#link-state[data-state=open]")
    page.wait_for_selector("#move-buttons button[data-target='1']")
    assert page.get_attribute("#play", "data-trial-token") == token
    page.wait_for_function(
        f"() => document.querySelectorAll('#log .msg:not(.msg-pending)').length >= {logged}"
    )

    # every activity the page shows from now on, as it shows it (a short walk may last less
    # than a slow machine takes between two looks)
    page.evaluate(
        "() => { const el = document.getElementById('activity'); window.shownActions = [];"
        " new MutationObserver(() => window.shownActions.push(el.dataset.action))"
        ".observe(el, {attributes: true, attributeFilter: ['data-action']}); }"
    )
    # walk the human to the farthest building that is not burning (the robots search them
    # all within a minute: unsearched ones are preferred while there are some)
    goal = view(
        page,
        "v.buildings.filter((b) => !b.fire && b.id !== v.human.location).sort((a, b) =>"
        " (a.searched - b.searched)"
        " || Math.hypot(b.x - v.shelter.x, b.y - v.shelter.y)"
        " - Math.hypot(a.x - v.shelter.x, a.y - v.shelter.y))[0].id",
    )
    page.click(f"#move-buttons button[data-target='{goal}']")
    page.wait_for_function("(b) => window.sartrust.view.human.location === b", arg=goal)
    assert "moving" in page.evaluate("() => window.shownActions")
    page.screenshot(path=str(shots / "play-3-arrived.png"))
    # search & assess it (unless a robot beat us to it)
    searched_by_us = not view(page, f"v.buildings.find((b) => b.id === {goal}).searched")
    if searched_by_us:
        assert page.is_enabled("#btn-search")
        page.click("#btn-search")
        page.wait_for_selector("#human-feedback[data-kind=ok]")
    page.wait_for_function(
        "(b) => window.sartrust.view.buildings.find((x) => x.id === b).searched", arg=goal
    )
    assert page.is_disabled("#btn-search")
    page.screenshot(path=str(shots / "play-4-searched.png"))
    commands_sent = view(
        page,
        "v.messages.filter((m) => m.sender === 'H' && ['inquire', 'instruct'].includes(m.type))"
        ".length",
    )
    assert commands_sent == 3
    assert page.get_attribute("#link-state", "data-state") == "open"  # still running

    # everything the page did is in the database, with its tick
    db = server["db"]
    ((trial_id, seed),) = rows(db, "select id, seed from trials where token = ?", token)
    assert seed == SEED
    kinds = ["inquire", "instruct", "inquire", "move"] + (["search"] if searched_by_us else [])
    inputs = rows(
        db,
        "select seq, kind, payload, accepted, tick from trial_inputs"
        " where trial_id = ? and source = 'participant' order by tick, position",
        trial_id,
        at_least=len(kinds),
    )
    assert [row[1] for row in inputs] == kinds
    assert [row[0] for row in inputs] == sorted(row[0] for row in inputs)
    assert all(row[4] > 0 for row in inputs)
    assert json.loads(inputs[1][2]) == {"kind": "instruct", "robot": "R2", "building": target}
    assert json.loads(inputs[3][2]) == {"kind": "move", "target": goal}
    human = rows(
        db,
        "select sender, receiver, type from relational_events where trial_id = ? and sender = 'H'"
        " order by tick, position",
        trial_id,
        at_least=3,
    )
    assert human == [("H", "R1", "inquire"), ("H", "R2", "instruct"), ("H", "R2", "inquire")]
    replies = rows(
        db,
        "select sender, type from relational_events where trial_id = ? and receiver = 'H'",
        trial_id,
        at_least=2,
    )
    assert "R1" in {s for s, _ in replies}
    assert {t for s, t in replies if s == "R2"} & {"comply", "refuse", "repair"}
    moves = rows(
        db,
        "select kind, data from game_events where trial_id = ? and actor = 'H' order by tick",
        trial_id,
        at_least=2,
    )
    assert moves[0][0] == "move" and json.loads(moves[0][1])["target"] == goal


def test_a_trial_ends_on_its_result_screen(page, serve, shots):
    server = serve(20)  # the five minutes of game time in 15 s
    page.set_default_timeout(PATIENCE_MS)
    page.goto(f"{server['base']}/play?seed={SEED}")
    page.wait_for_selector("#link-state[data-state=open]")
    token = page.get_attribute("#play", "data-trial-token")
    page.select_option("#cmd-robot", "R1")
    page.keyboard.press("q")  # Status? to R1, and again: ignored once the trial is over
    page.keyboard.press("q")

    # the trial ends (success, explosion or time limit)
    page.wait_for_selector("#result:not([hidden])")
    page.screenshot(path=str(shots / "play-5-result.png"))
    title = page.inner_text("#result-title")
    assert title in ("Mission complete", "Mission failed")
    assert page.inner_text("#result-reason")
    outcome = view(page, "v.outcome")
    assert (outcome["result"] == "success") == (title == "Mission complete")
    assert page.get_attribute("#link-state", "data-state") == "ended"
    assert page.is_disabled("#btn-status")

    # the outcome and the commands counted on the screen are the database's
    db = server["db"]
    ((trial_id,),) = rows(db, "select id from trials where token = ?", token)
    ((success, reason, n_commands),) = rows(
        db,
        "select success, reason, n_commands from outcomes where trial_id = ?",
        trial_id,
        at_least=1,
    )
    assert bool(success) == (outcome["result"] == "success")
    assert reason == outcome["reason"]
    sent = rows(
        db,
        "select type from relational_events where trial_id = ? and sender = 'H'",
        trial_id,
    )
    inquiries = sum(t == "inquire" for (t,) in sent)
    assert n_commands == len(sent) == inquiries  # only Status? was sent
    assert page.inner_text("#result-commands").startswith(
        f"{n_commands} ({inquiries} Status?, 0 Go!)"
    )
    assert rows(db, "select status from trials where id = ?", trial_id) == [("ended",)]
