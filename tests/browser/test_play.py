"""A whole trial in a real browser against the real server.

Starts `sartrust serve` (uvicorn, in a subprocess, its own SQLite file, game time 10x wall
time), opens `/play?seed=N` in Debian's chromium, plays by clicking and typing: Status? and
Go! to the robots (their replies appear in the message log), walks the human to a building,
searches it, and waits for the end of the trial and its result screen. Then it reads the
database and checks that what the page did is there: the inputs with their ticks, the
relational events of the commands and replies, the human's search, the outcome.
"""

from __future__ import annotations

import json
import sqlite3

import pytest

from tests.live.server_process import ServerProcess

pytestmark = [pytest.mark.browser, pytest.mark.slow]

SEED = 7
TIME_SCALE = 10


@pytest.fixture
def server(tmp_path):
    db = tmp_path / "trial.sqlite"
    log = tmp_path / "server.log"
    server = ServerProcess(f"sqlite:///{db}", log, "--time-scale", str(TIME_SCALE)).start()
    yield {"base": server.base, "db": db, "log": log}
    server.stop()


def view(page, expr: str):
    return page.evaluate(f"() => {{ const v = window.sartrust.view; return {expr}; }}")


def n_log(page) -> int:
    return page.locator("#log .msg:not(.msg-pending)").count()


def test_play_a_trial_in_the_browser(page, server, shots):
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

    # walk the human to the farthest building that is not burning and not yet searched
    goal = view(
        page,
        "v.buildings.filter((b) => !b.fire && !b.searched).sort((a, b) =>"
        " Math.hypot(b.x - v.shelter.x, b.y - v.shelter.y)"
        " - Math.hypot(a.x - v.shelter.x, a.y - v.shelter.y))[0].id",
    )
    page.click(f"#move-buttons button[data-target='{goal}']")
    page.wait_for_function(
        "(b) => { const h = window.sartrust.view.human;"
        " return h.action === 'moving' && h.target === b"
        " && document.getElementById('activity').dataset.action === 'moving'; }",
        arg=goal,
    )
    page.screenshot(path=str(shots / "play-3-moving.png"))
    page.wait_for_function(
        "(b) => window.sartrust.view.human.location === b", arg=goal, timeout=20_000
    )
    # search & assess it (unless a robot beat us to it)
    if not view(page, f"v.buildings.find((b) => b.id === {goal}).searched"):
        assert page.is_enabled("#btn-search")
        page.click("#btn-search")
        page.wait_for_function(
            "() => ['search', 'idle'].includes(window.sartrust.view.human.action)"
        )
        page.wait_for_selector("#human-feedback[data-kind=ok]")
    page.wait_for_function(
        "(b) => window.sartrust.view.buildings.find((x) => x.id === b).searched",
        arg=goal,
        timeout=20_000,
    )
    assert page.is_disabled("#btn-search")
    page.screenshot(path=str(shots / "play-4-searched.png"))
    commands_sent = view(
        page,
        "v.messages.filter((m) => m.sender === 'H' && ['inquire', 'instruct'].includes(m.type))"
        ".length",
    )
    assert commands_sent == 3

    # the trial ends (success, explosion or time limit: at 10x at most 30 s of wall time)
    page.wait_for_selector("#result:not([hidden])", timeout=90_000)
    page.screenshot(path=str(shots / "play-5-result.png"))
    title = page.inner_text("#result-title")
    assert title in ("Mission complete", "Mission failed")
    assert page.inner_text("#result-reason")
    assert page.inner_text("#result-commands").startswith("3 (2 Status?, 1 Go!)")
    outcome = view(page, "v.outcome")
    assert (outcome["result"] == "success") == (title == "Mission complete")
    assert page.get_attribute("#link-state", "data-state") == "ended"
    assert page.is_disabled("#btn-status")

    # everything the page did is in the database, with its tick
    con = sqlite3.connect(server["db"])
    try:
        (trial_id, seed, status) = con.execute(
            "select id, seed, status from trials where token = ?", (token,)
        ).fetchone()
        assert seed == SEED
        assert status == "ended"
        inputs = con.execute(
            "select seq, kind, payload, accepted, tick from trial_inputs"
            " where trial_id = ? and source = 'participant' order by tick, position",
            (trial_id,),
        ).fetchall()
        kinds = [row[1] for row in inputs]
        assert kinds[:4] == ["inquire", "instruct", "inquire", "move"]
        assert [row[0] for row in inputs] == sorted(row[0] for row in inputs)
        assert all(row[4] > 0 for row in inputs)
        assert json.loads(inputs[1][2]) == {"kind": "instruct", "robot": "R2", "building": target}
        events = con.execute(
            "select sender, receiver, type from relational_events where trial_id = ?"
            " order by tick, position",
            (trial_id,),
        ).fetchall()
        human = [e for e in events if e[0] == "H"]
        assert human == [("H", "R1", "inquire"), ("H", "R2", "instruct"), ("H", "R2", "inquire")]
        replies = [e for e in events if e[1] == "H"]
        assert ("R1", "H") in {(s, r) for s, r, _ in replies}
        assert {t for s, _, t in replies if s == "R2"} & {"comply", "refuse", "repair"}
        moves = con.execute(
            "select count(*) from game_events where trial_id = ? and actor = 'H'", (trial_id,)
        ).fetchone()[0]
        assert moves >= 2  # at least the walk and the arrival
        (success, reason, n_commands) = con.execute(
            "select success, reason, n_commands from outcomes where trial_id = ?", (trial_id,)
        ).fetchone()
        assert bool(success) == (outcome["result"] == "success")
        assert reason == outcome["reason"]
        assert n_commands == 3
    finally:
        con.close()
