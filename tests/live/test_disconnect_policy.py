"""Disconnect policies per phase, on the real app, database and websocket endpoint, with the
server's clock replaced by a manual one (the grace passes when the test says so, whatever the
load): the participant's socket closes, the game pauses, and past the phase's grace the server
applies the policy — marked invalid, finished by the robots at full autonomy, counted as a
failure, or the participation ended with its outcome — logged as the trial's status reason and
control inputs, so that a replay of the logged inputs ends the game exactly as it ended."""

from __future__ import annotations

import asyncio
import json
import re
from collections import defaultdict

import pytest
from starlette.testclient import TestClient

from app.game.engine import replay
from app.game.inputs import parse_input
from app.game.settings import GameSettings
from app.live.policy import REASONS
from app.live.rooms.clock import ManualClock
from app.live.settings import LiveSettings
from app.study.service import DISCONNECT_END
from app.web.config import Settings
from app.web.main import create_app
from tests.admission import AGREE
from tests.live.conftest import call, recv_until, rows, wait_status

PROTOCOL = """\
name: policies
practice: {{min_trials: 1, max_trials: 2}}
main: {{trials_per_condition: 1}}
game: {{time_limit: 20, explosion_time_min: 12, explosion_time_max: 18}}
outcomes:
  timed_out: {{code: CGONE7}}
on_disconnect:
  practice: {practice}
  main: {main}
"""
TOKEN = re.compile(r'data-trial-token="([^"]+)"')


@pytest.fixture
def make_study(db_url, tmp_path):
    clients: list[TestClient] = []

    def make(practice: str, main: str = "{action: invalid}", pause_limit: float = 5.0):
        path = tmp_path / "policies.yaml"
        path.write_text(PROTOCOL.format(practice=practice, main=main))
        clock = ManualClock()
        # no writer or compute process: the policies do not depend on them
        live = LiveSettings(
            time_scale=10.0, writer="thread", compute="thread", pause_limit=pause_limit
        )
        app = create_app(Settings(database_url=db_url, protocol=path, live=live), clock=clock)
        client = TestClient(app)
        client.__enter__()
        clients.append(client)
        return client, clock

    yield make
    for client in reversed(clients):
        client.__exit__(None, None, None)


def enter(client: TestClient) -> tuple[str, str]:
    """A participant through consent and instructions to their first practice game: their code
    and the game's trial token."""
    r = client.post("/study?PROLIFIC_PID=pol1", data=AGREE, follow_redirects=False)
    assert r.status_code == 303, r.text[:300]
    code = r.headers["location"].split("/")[2]
    r = client.post(r.headers["location"], data={}, follow_redirects=True)
    return code, TOKEN.search(r.text).group(1)


def play_and_leave(client: TestClient, clock: ManualClock, token: str) -> None:
    """Connect to the game, let it run a few ticks, close the socket: the game pauses."""
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, lambda m: m["type"] == "state")
        call(client, clock.advance, 0.05)
        recv_until(ws, lambda m: m["type"] == "tick")
    wait_status(client, token, "paused")


def trial(client: TestClient, token: str) -> dict:
    return client.get(f"/api/trials/{token}").json()


def trial_id_of(db_url: str, token: str) -> int:
    return rows(db_url, "select id from trials where token = :t", t=token)[0][0]


def past_grace(client: TestClient, clock: ManualClock, seconds: float) -> None:
    """Let `seconds` of the server's clock pass, then wait for the hooks the sweep started."""
    call(client, clock.advance, seconds)
    manager = client.app.state.live

    async def hooks() -> None:
        await asyncio.gather(*list(manager._hook_tasks))
        await manager.writer.flush()

    call(client, hooks)


def inputs_of(db_url: str, trial_id: int) -> list[tuple]:
    return rows(
        db_url,
        "select tick, source, kind, payload from trial_inputs where trial_id = :i "
        "order by tick, position",
        i=trial_id,
    )


def replayed_outcome(db_url: str, trial_id: int) -> dict:
    (seed, settings, autonomy) = rows(
        db_url, "select seed, settings, autonomy from trials where id = :i", i=trial_id
    )[0]
    by_tick = defaultdict(list)
    for tick, _, _, payload in inputs_of(db_url, trial_id):
        by_tick[tick].append(parse_input(json.loads(payload)))
    gs = GameSettings.model_validate(json.loads(settings))
    game, _ = replay(seed, gs, json.loads(autonomy), by_tick)
    o = game.outcome
    return {"success": o.success, "reason": o.reason, "time": o.time}


def stored_outcome(db_url: str, trial_id: int) -> dict:
    ((success, reason, time),) = rows(
        db_url, "select success, reason, time from outcomes where trial_id = :i", i=trial_id
    )
    return {"success": bool(success), "reason": reason, "time": time}


def test_before_the_grace_nothing_happens_and_a_return_resumes(make_study):
    client, clock = make_study("{grace_seconds: 3, action: failure}")
    _, token = enter(client)
    play_and_leave(client, clock, token)
    call(client, clock.advance, 2.5)  # within the grace
    assert trial(client, token)["status"] == "paused"
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        state = recv_until(ws, lambda m: m["type"] == "state")[-1]
        assert state["status"] == "running"
    wait_status(client, token, "paused")
    call(client, clock.advance, 2.5)  # the grace starts afresh at each disconnection
    assert trial(client, token)["status"] == "paused"


def test_invalid_marks_the_game_invalid_and_the_participant_moves_on(make_study, db_url):
    client, clock = make_study("{grace_seconds: 2, action: invalid}")
    code, token = enter(client)
    play_and_leave(client, clock, token)
    past_grace(client, clock, 3.0)
    t = trial(client, token)
    assert (t["status"], t["status_reason"]) == ("invalid", REASONS["invalid"])
    r = client.get(f"/p/{code}", follow_redirects=True)
    assert 'data-page-kind="practice"' in r.text  # on to the next page


def test_failure_ends_the_game_failed_with_a_logged_abandon(make_study, db_url):
    client, clock = make_study("{grace_seconds: 2, action: failure}")
    code, token = enter(client)
    play_and_leave(client, clock, token)
    past_grace(client, clock, 3.0)
    call(client, clock.advance, 0.05)  # the abandon applies at the next tick
    wait_status(client, token, "ended")
    trial_id = trial_id_of(db_url, token)
    assert trial(client, token)["status"] == "ended"
    logged = inputs_of(db_url, trial_id)
    assert [(src, kind) for _, src, kind, _ in logged] == [("controller", "abandon")]
    outcome = stored_outcome(db_url, trial_id)
    assert (outcome["success"], outcome["reason"]) == (False, "abandoned")
    assert replayed_outcome(db_url, trial_id) == pytest.approx(outcome)
    steps = rows(
        db_url,
        "select from_status, to_status, reason from trial_transitions where trial_id = :i "
        "order by id",
        i=trial_id,
    )
    assert steps[-2:] == [
        ("paused", "running", REASONS["failure"]),
        ("running", "ended", "abandoned"),
    ]
    r = client.get(f"/p/{code}", follow_redirects=True)
    assert 'data-page-kind="practice"' in r.text  # a played game: on to the practice page


def test_robots_finish_the_game_at_full_autonomy(make_study, db_url):
    client, clock = make_study("{grace_seconds: 2, action: robots}")
    _, token = enter(client)
    play_and_leave(client, clock, token)
    past_grace(client, clock, 3.0)
    assert trial(client, token)["status"] == "running"  # without anybody connected
    call(client, clock.advance, 2.5)  # the game's 20 s at time scale 10: 2 s of the clock
    wait_status(client, token, "ended")
    trial_id = trial_id_of(db_url, token)
    logged = inputs_of(db_url, trial_id)
    autonomy = [(src, json.loads(p)) for _, src, kind, p in logged if kind == "set_autonomy"]
    assert autonomy == [
        ("controller", {"kind": "set_autonomy", "robot": "R1", "level": 1.0}),
        ("controller", {"kind": "set_autonomy", "robot": "R2", "level": 1.0}),
    ]
    changes = rows(
        db_url, "select robot, level from autonomy_changes where trial_id = :i order by id",
        i=trial_id,
    )  # fmt: skip
    assert changes[-2:] == [("R1", 1.0), ("R2", 1.0)]
    outcome = stored_outcome(db_url, trial_id)
    assert replayed_outcome(db_url, trial_id) == pytest.approx(outcome)


def test_each_phase_has_its_own_policy_and_end_ends_the_participation(make_study, db_url):
    client, clock = make_study(
        "{grace_seconds: 2, action: failure}", "{grace_seconds: 4, action: end}"
    )
    code, token = enter(client)
    stored = rows(db_url, "select kind, on_disconnect from trials order by id")
    assert [(k, json.loads(p)["action"]) for k, p in stored] == [("practice", "failure")]
    play_and_leave(client, clock, token)
    past_grace(client, clock, 3.0)
    call(client, clock.advance, 0.05)
    wait_status(client, token, "ended")
    # on to the main phase: the practice page, the trust survey, the first team
    r = client.get(f"/p/{code}", follow_redirects=True)
    for form in ({"choice": "done"}, {"r1": "6", "r2": "4"}, {}):
        action = re.search(r'<form method="post" action="([^"]+)"', r.text).group(1)
        r = client.post(action, data=form, follow_redirects=True)
    main = TOKEN.search(r.text).group(1)
    kinds = rows(db_url, "select kind, on_disconnect from trials order by id")
    assert json.loads(kinds[-1][1]) == {"grace_seconds": 4.0, "action": "end",
                                        "outcome": "timed_out"}  # fmt: skip
    play_and_leave(client, clock, main)
    past_grace(client, clock, 3.0)  # within the main phase's longer grace
    assert trial(client, main)["status"] == "paused"
    past_grace(client, clock, 2.0)
    t = trial(client, main)
    assert (t["status"], t["status_reason"]) == ("invalid", REASONS["end"])
    ((status, outcome, outcome_code),) = rows(
        db_url, "select status, outcome, outcome_code from study_participants where code = :c",
        c=code,
    )  # fmt: skip
    assert (status, outcome, outcome_code) == ("dropped", "timed_out", "CGONE7")
    reasons = rows(
        db_url, "select t.reason from study_transitions t join study_participants p on "
        "p.id = t.participant_id where p.code = :c order by t.id", c=code,
    )  # fmt: skip
    assert reasons[-1] == (DISCONNECT_END,)
    page = client.get(f"/p/{code}", follow_redirects=True)
    assert "data-disconnected" in page.text and 'data-outcome="timed_out"' in page.text
    assert 'data-outcome-code="CGONE7"' in page.text


def test_without_a_grace_the_pause_limit_holds(make_study):
    client, clock = make_study("{action: failure}", pause_limit=4.0)
    _, token = enter(client)
    play_and_leave(client, clock, token)
    past_grace(client, clock, 3.0)
    assert trial(client, token)["status"] == "paused"
    past_grace(client, clock, 2.0)
    call(client, clock.advance, 0.05)
    wait_status(client, token, "ended")
