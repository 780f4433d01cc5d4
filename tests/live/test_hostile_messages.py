"""Messages a hostile client may send: each is refused or contained, and no trial dies of one."""

from __future__ import annotations

import pytest

from app.data.models import utcnow
from app.game.inputs import Move
from app.live.rooms import messages as p
from app.live.rooms.input_gate import Pending
from tests.live.conftest import call, new_trial, recv_until, send_input

BIG = 18446744073709551616  # 2**64: past orjson's integers, and any building
pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def db_url(migrated_sqlite_url) -> str:
    """The protocol's edge is the same on every database: SQLite only (migrated,
    ``tests/conftest.py``)."""
    return migrated_sqlite_url


def _input(inp: str) -> str:
    return '{"v":1,"type":"input","seq":1,"input":' + inp + "}"


def _is(kind):
    return lambda m: m["type"] == kind


def _ack(seq):
    return lambda m: m["type"] == "ack" and m["seq"] == seq


def _rows(query, token):
    (trial_id,) = query("select id from trials where token = :t", t=token)[0]
    return query(
        "select seq, kind, accepted, reason from trial_inputs where trial_id = :i order by id",
        i=trial_id,
    )


@pytest.mark.parametrize(
    ("text", "code"),
    [
        (_input(f'{{"kind":"move","target":{BIG}}}'), "bad_input"),
        ('{"v":1,"type":"input","seq":1,"input":{"kind":"move","target":1000}}', "bad_input"),
        ('{"v":1,"type":"input","seq":1,"input":{"kind":"move","target":-1}}', "bad_input"),
        ('{"v":1,"type":"input","seq":1,"input":{"kind":"move","target":2.0}}', "bad_input"),
        ('{"v":1,"type":"input","seq":1,"input":{"kind":"move","target":true}}', "bad_input"),
        ('{"v":1,"type":"input","seq":1,"input":{"kind":"move","target":"3"}}', "bad_input"),
        (_input(f'{{"kind":"instruct","robot":"R1","building":{2**63}}}'), "bad_input"),
        (
            '{"v":1,"type":"input","seq":1,"input":{"kind":"inquire","robot":"R1\\u0000"}}',
            "bad_input",
        ),
        ('{"v":1,"type":"input","seq":"101","input":{"kind":"search"}}', "malformed"),
        ('{"v":1,"type":"input","seq":true,"input":{"kind":"search"}}', "malformed"),
        ('{"v":1,"type":"input","seq":1.0,"input":{"kind":"search"}}', "malformed"),
        ('{"v":1,"type":"input","seq":2147483648,"input":{"kind":"search"}}', "malformed"),
        ('{"v":true,"type":"ping"}', "bad_version"),
        ('{"v":1.0,"type":"ping"}', "bad_version"),
        ("[" * 2000 + "]" * 2000, "malformed"),
        ('{"a":' * 600 + "1" + "}" * 600, "malformed"),
        ('{"v":1,"type":"ping","x":NaN}', "malformed"),
        (
            '{"v":1,"type":"input","seq":1,"input":{"kind":"set_autonomy","robot":"R1","level":1}}',
            "forbidden_input",
        ),
    ],
)
def test_refused_at_the_edge_with_a_reason_and_nothing_changes(client, query, text, code):
    token = new_trial(client)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, _is("state"))
        ws.send_text(text)
        error = recv_until(ws, _is("error"))[-1]
        assert error["code"] == code and error["message"]
        # the trial goes on: a good input is applied and acked, the socket is open
        send_input(ws, 1, {"kind": "inquire", "robot": "R1"})
        ack = recv_until(ws, _ack(1))[-1]
        assert ack["accepted"] is True
        recv_until(ws, lambda m: m["type"] == "tick" and m["tick"] > ack["tick"] + 2)
    assert _rows(query, token) == [(1, "inquire", 1, None)]


def test_a_game_that_raises_on_an_input_rejects_that_input_and_goes_on(client, query, monkeypatch):
    """A step that fails is run again without the input: it is acked as not applied."""
    from app.game.engine import Game

    real_step = Game.step

    def step(self, inputs=()):
        if any(getattr(i, "kind", "") == "treat" for i in inputs):
            self.tick += 5  # a half-done step: the rebuilt game must not keep this
            raise RuntimeError("boom")
        return real_step(self, inputs)

    monkeypatch.setattr(Game, "step", step)
    token = new_trial(client)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, _is("state"))
        send_input(ws, 1, {"kind": "inquire", "robot": "R1"})
        first = recv_until(ws, _ack(1))[-1]
        send_input(ws, 2, {"kind": "treat"})
        ack = recv_until(ws, _ack(2))[-1]
        assert ack["accepted"] is False and ack["reason"].startswith(p.NOT_APPLIED)
        ticks = recv_until(ws, lambda m: m["type"] == "tick" and m["tick"] >= ack["tick"] + 3)
        assert [m["tick"] for m in ticks if m["type"] == "tick"] == list(
            range(ack["tick"], ack["tick"] + 4)
        )
        send_input(ws, 3, {"kind": "search"})
        assert recv_until(ws, _ack(3))[-1]["tick"] > ack["tick"]
    assert first["tick"] < ack["tick"]
    rows = _rows(query, token)
    assert rows[0] == (1, "inquire", 1, None)
    assert rows[1][:3] == (2, "treat", 0) and rows[1][3].startswith(p.NOT_APPLIED)
    assert rows[2][:2] == (3, "search")
    # the room's game is the game of the logged inputs, the failed one left out
    room = client.app.state.live.room(token)
    from app.game.engine import replay
    from app.game.settings import GameSettings

    monkeypatch.setattr(Game, "step", real_step)
    game, _ = replay(
        3, GameSettings(), {"R1": 0.9, "R2": 0.1}, dict(room.applied), until_tick=room.game.tick
    )
    assert game.human_view() == room.game.human_view()


def _poison(room, seq: int) -> None:
    """What an earlier version let in: a building number past 64 bits, queued as applied."""
    room.last_seq = seq
    room.queued_seqs.add(seq)
    room.pending.append(Pending(seq, Move(BIG), utcnow()))


def test_an_unencodable_view_does_not_stop_the_trial_and_it_recovers_on_restart(make_client, query):
    client = make_client()
    token = new_trial(client)
    manager = client.app.state.live
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, _is("state"))
        call(client, _async(lambda: _poison(manager.room(token), 1)))
        ack = recv_until(ws, _ack(1))[-1]
        assert ack["accepted"] is False and "no building" in ack["reason"]
        recv_until(ws, lambda m: m["type"] == "tick" and m["tick"] >= ack["tick"] + 3)
    client.__exit__(None, None, None)
    assert query("select status from trials where token = :t", t=token) == [("paused",)]
    # a restart replays the poisoned input and the trial runs on
    client = make_client()
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        state = recv_until(ws, _is("state"))[-1]
        assert state["status"] == "running" and state["last_seq"] == 1
        ticks = recv_until(ws, lambda m: m["type"] == "tick" and m["tick"] >= state["tick"] + 3)
        assert all(m["type"] != "error" for m in ticks)
        send_input(ws, 2, {"kind": "search"})
        assert recv_until(ws, _ack(2))[-1]["type"] == "ack"
        assert not client.app.state.live.room(token).failed


def _async(fn):
    async def run():
        fn()

    return run
