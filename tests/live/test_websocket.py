"""The websocket protocol through the real ASGI app (TestClient websockets)."""

from __future__ import annotations

import json

import pytest
from starlette.websockets import WebSocketDisconnect

from app.game.engine import replay
from app.game.inputs import parse_input
from app.game.settings import GameSettings
from app.live.rooms.clock import ManualClock
from app.live.rooms.messages import server_message_adapter
from tests.live.conftest import call, new_trial, recv_until, send_input, wait_status


def _is(kind):
    return lambda m: m["type"] == kind


def _ack(seq):
    return lambda m: m["type"] == "ack" and m["seq"] == seq


def test_play_redirects_to_a_page_of_a_new_pending_trial(client, query):
    response = client.get("/play?seed=7", follow_redirects=False)
    assert response.status_code == 303
    token = response.headers["location"].rsplit("/", 1)[1]
    page = client.get(f"/play/{token}")
    assert page.status_code == 200 and token in page.text
    assert query("select seed, status, kind from trials where token = :t", t=token) == [
        (7, "pending", "demo")
    ]
    assert client.get("/play/notatoken123").status_code == 404
    assert client.get("/play?seed=-1").status_code == 422


def test_state_then_ticks_with_patches_that_rebuild_the_view(client):
    token = new_trial(client)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        state = json.loads(ws.receive_text())
        server_message_adapter.validate_python(state)
        assert state["type"] == "state" and state["v"] == 1 and state["status"] == "running"
        assert state["tick_rate"] == 10 and state["time_scale"] == 10
        view = dict(state["view"])
        ticks = recv_until(ws, lambda m: m["type"] == "tick" and m["tick"] >= 15)
        for m in ticks:
            server_message_adapter.validate_python(m)
            if m["type"] == "tick":
                view.update(m["patch"])
        # patches carry only what changed: the static map is not re-sent
        assert all("buildings" not in m["patch"] for m in ticks[1:] if m["type"] == "tick")
        game, _ = replay(
            3, GameSettings(), {"R1": 0.9, "R2": 0.1}, {}, until_tick=ticks[-1]["tick"]
        )
        assert view == game.human_view()


def test_input_is_committed_with_its_events_before_the_ack(client, query):
    token = new_trial(client)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, _is("state"))
        send_input(ws, 1, {"kind": "inquire", "robot": "R1"})
        ack = recv_until(ws, _ack(1))[-1]
        assert ack["accepted"] is True and ack["reason"] is None
        # at the moment the ack arrives, the input and what it caused are in the database
        (trial_id,) = query("select id from trials where token = :t", t=token)[0]
        assert query(
            "select seq, tick, kind, source, accepted from trial_inputs where trial_id = :i",
            i=trial_id,
        ) == [(1, ack["tick"], "inquire", "participant", 1)]
        assert query(
            "select tick, sender, receiver, type, text from relational_events"
            " where trial_id = :i and tick <= :k",
            i=trial_id,
            k=ack["tick"],
        ) == [(ack["tick"], "H", "R1", "inquire", "Status?")]
        # the reply comes a second of game time later, and changes the view
        msgs = recv_until(
            ws,
            lambda m: m["type"] == "tick" and len(m["patch"].get("messages") or []) >= 2,
        )
        reply = msgs[-1]["patch"]["messages"][1]
        assert (reply["sender"], reply["type"]) == ("R1", "report")
        assert msgs[-1]["tick"] == ack["tick"] + 10
        # a rejected input is acked as not accepted, and logged
        send_input(ws, 2, {"kind": "treat"})
        ack2 = recv_until(ws, _ack(2))[-1]
        assert ack2["accepted"] is False and "building" in ack2["reason"]
        assert query(
            "select accepted, reason from trial_inputs where trial_id = :i and seq = 2", i=trial_id
        ) == [(0, ack2["reason"])]


def test_moving_the_human_changes_the_game(client):
    token = new_trial(client)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        state = recv_until(ws, _is("state"))[-1]
        start = state["view"]["positions"]["H"]
        send_input(ws, 1, {"kind": "move", "target": 1})
        assert recv_until(ws, _ack(1))[-1]["accepted"]
        moved = recv_until(
            ws,
            lambda m: (
                m["type"] == "tick"
                and "positions" in m["patch"]
                and m["patch"]["positions"]["H"] != start
            ),
        )
        assert moved


BAD = [
    ("not json", "malformed"),
    ("[1, 2]", "malformed"),
    ('{"type": "input", "seq": 1, "input": {"kind": "search"}}', "bad_version"),
    ('{"v": 2, "type": "ping"}', "bad_version"),
    ('{"v": 1, "type": "teleport"}', "unknown_type"),
    ('{"v": 1}', "unknown_type"),
    ('{"v": 1, "type": "input", "seq": "one", "input": {"kind": "search"}}', "malformed"),
    ('{"v": 1, "type": "input", "seq": 0, "input": {"kind": "search"}}', "malformed"),
    ('{"v": 1, "type": "input", "seq": 5, "input": {"kind": "fly"}}', "bad_input"),
    ('{"v": 1, "type": "input", "seq": 5, "input": {"kind": "move"}}', "bad_input"),
    ('{"v": 1, "type": "input", "seq": 5, "input": {"kind": "move", "target": 2.5}}', "bad_input"),
    (
        '{"v": 1, "type": "input", "seq": 5, "input": {"kind": "set_autonomy", "robot": "R1", "level": 0}}',
        "forbidden_input",
    ),
    ('{"v": 1, "type": "input", "seq": 5, "input": {"kind": "search"}, "extra": 1}', "malformed"),
    ("x" * 5000, "too_large"),
]


def test_bad_messages_are_answered_and_change_nothing(client, query):
    token = new_trial(client)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, _is("state"))
        for text, code in BAD:
            ws.send_text(text)
            err = recv_until(ws, _is("error"))[-1]
            assert err["code"] == code, (text, err)
            server_message_adapter.validate_python(err)
        (trial_id,) = query("select id from trials where token = :t", t=token)[0]
        assert query("select count(*) from trial_inputs where trial_id = :i", i=trial_id) == [(0,)]
        # the connection still works; seq 5 was never used by the refused messages
        send_input(ws, 5, {"kind": "search"})
        assert recv_until(ws, _ack(5))[-1]["seq"] == 5
        # a resend of an applied input gets the same ack again and is not applied twice
        send_input(ws, 5, {"kind": "search"})
        again = recv_until(ws, _is("ack"))[-1]
        send_input(ws, 3, {"kind": "search"})
        assert recv_until(ws, _is("error"))[-1]["code"] == "duplicate_seq"
        ws.send_text('{"v": 1, "type": "ping"}')
        recv_until(ws, _is("pong"))
    assert again["seq"] == 5
    assert query("select count(*) from trial_inputs where trial_id = :i", i=trial_id) == [(1,)]


def test_forged_token_is_refused_and_closed(client):
    with client.websocket_connect("/ws/trial/forged-token-123456") as ws:
        err = json.loads(ws.receive_text())
        assert (err["type"], err["code"]) == ("error", "unknown_trial")
        with pytest.raises(WebSocketDisconnect) as exc:
            ws.receive_text()
        assert exc.value.code == 4404
    assert client.get("/api/trials/forged-token-123456").status_code == 404


def _status(client, token):
    return client.get(f"/api/trials/{token}").json()


def test_disconnect_pauses_and_reconnect_resumes_with_full_state(make_client, query):
    clock = ManualClock()
    client = make_client(clock=clock)  # 10 ticks/s at time scale 10: one every 0.01 s
    token = new_trial(client)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, _is("state"))
        send_input(ws, 1, {"kind": "inquire", "robot": "R2"})
        call(client, clock.advance, 0.01)
        recv_until(ws, _ack(1))
        call(client, clock.advance, 0.2)
        last = recv_until(ws, lambda m: m["type"] == "tick" and m["tick"] >= 20)[-1]
    wait_status(client, token, "paused")
    paused_at = _status(client, token)["tick"]
    call(client, clock.advance, 0.3)  # 30 ticks' time, if it were running
    assert _status(client, token)["tick"] == paused_at
    assert paused_at >= last["tick"]
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        state = json.loads(ws.receive_text())
        assert state["type"] == "state"
        assert state["status"] == "running" and state["last_seq"] == 1
        assert state["tick"] == paused_at
        assert [m["type"] for m in state["view"]["messages"]][:1] == ["inquire"]
        # the socket that resumed the trial is told so, right after its state
        resumed = json.loads(ws.receive_text())
        assert resumed == {"v": 1, "type": "resumed", "tick": paused_at, "time": state["time"]}
        view = dict(state["view"])
        call(client, clock.advance, 0.055)
        more = recv_until(ws, lambda m: m["type"] == "tick" and m["tick"] >= paused_at + 5)
        assert [m["tick"] for m in more] == list(range(paused_at + 1, paused_at + 6))
        for m in more:
            view.update(m["patch"])
    (trial_id,) = query("select id from trials where token = :t", t=token)[0]
    steps = query(
        "select from_status, to_status, reason from trial_transitions where trial_id = :i order by id",
        i=trial_id,
    )
    assert steps[:4] == [
        (None, "pending", "created"),
        ("pending", "running", "connected"),
        ("running", "paused", "disconnected"),
        ("paused", "running", "reconnected"),
    ]
    # patches after a reconnect still rebuild the engine's view exactly
    rows = query(
        "select tick, payload from trial_inputs where trial_id = :i order by tick, position",
        i=trial_id,
    )
    by_tick: dict[int, list] = {}
    for tick, payload in rows:
        by_tick.setdefault(tick, []).append(parse_input(json.loads(payload)))
    game, _ = replay(3, GameSettings(), {"R1": 0.9, "R2": 0.1}, by_tick, until_tick=view["tick"])
    assert view == game.human_view()


def test_a_second_socket_sees_no_resumed_and_the_first_connect_none_either(make_client):
    clock = ManualClock()
    client = make_client(clock=clock)
    token = new_trial(client)
    with client.websocket_connect(f"/ws/trial/{token}") as first:
        assert json.loads(first.receive_text())["type"] == "state"
        assert json.loads(first.receive_text())["type"] == "tick"  # no resumed on starting
        with client.websocket_connect(f"/ws/trial/{token}") as second:
            assert json.loads(second.receive_text())["type"] == "state"
            call(client, clock.advance, 0.01)
            assert json.loads(second.receive_text())["type"] == "tick"  # running: no resumed
        assert json.loads(first.receive_text())["type"] == "tick"


def test_pause_limit_marks_the_trial_invalid(make_client):
    clock = ManualClock()
    client = make_client(clock=clock, pause_limit=0.3)
    token = new_trial(client)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, _is("tick"))
    wait_status(client, token, "paused")
    call(client, clock.advance, 0.5)  # past the limit at the sweeper's next look
    wait_status(client, token, "invalid")
    call(client, client.app.state.live.writer.flush)
    assert "pause limit" in _status(client, token)["status_reason"]
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        err = json.loads(ws.receive_text())
        assert err["code"] == "trial_closed"
        with pytest.raises(WebSocketDisconnect) as exc:
            ws.receive_text()
        assert exc.value.code == 4410
    # an unused demo trial also expires, freeing its slot
    idle = new_trial(client)
    call(client, clock.advance, 0.5)
    wait_status(client, idle, "invalid")


def test_demo_trials_are_capped_and_can_be_switched_off(make_client):
    client = make_client(demo_max_trials=2)
    new_trial(client)
    new_trial(client)
    full = client.get("/play?seed=1", follow_redirects=False)
    assert full.status_code == 429 and "All demo games are taken" in full.text
    off = make_client(demo_enabled=False)
    assert off.get("/play?seed=1", follow_redirects=False).status_code == 404


def test_a_trial_runs_to_its_outcome_and_ends(make_client, query):
    client = make_client(time_scale=200.0)
    token = new_trial(client, seed=11)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        msgs = recv_until(ws, _is("ended"), limit=10000)
        ended = msgs[-1]
        server_message_adapter.validate_python(ended)
        assert ended["status"] == "ended" and ended["outcome"]["result"] == "failure"
        send_input(ws, 1, {"kind": "search"})
        assert recv_until(ws, _is("error"))[-1]["code"] == "out_of_place"
    status = _status(client, token)
    assert status["status"] == "ended" and status["outcome"] == ended["outcome"]
    (trial_id,) = query("select id from trials where token = :t", t=token)[0]
    assert query("select success, reason from outcomes where trial_id = :i", i=trial_id) == [
        (0, ended["outcome"]["reason"])
    ]
    # connecting to an ended trial gives its final state and the outcome
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        assert json.loads(ws.receive_text())["type"] == "state"
        assert json.loads(ws.receive_text())["type"] == "ended"
