"""The live server on an injected clock: ticks, pauses and the pause limit happen when the test
moves time, at exact instants, so the test waits on them instead of sleeping."""

from __future__ import annotations

import asyncio
import json

from app.live.rooms.clock import ManualClock
from tests.live.conftest import call, new_trial, recv_until, wait_status


def _ticks(messages):
    return [m["tick"] for m in messages if m["type"] == "tick"]


def test_manual_clock_wakes_sleepers_in_order_and_only_when_due():
    clock = ManualClock(start=5.0)
    woke: list[tuple[str, float]] = []

    async def sleeper(name: str, delay: float) -> None:
        await clock.sleep(delay)
        woke.append((name, clock.now()))

    async def main() -> None:
        tasks = [asyncio.create_task(sleeper(n, d)) for n, d in (("b", 2.0), ("a", 1.0))]
        await asyncio.sleep(0)
        await clock.advance(0.5)
        assert woke == [] and clock.now() == 5.5
        await clock.advance(2.0)
        await asyncio.gather(*tasks)
        assert woke == [("a", 6.0), ("b", 7.0)] and clock.now() == 7.5

    asyncio.run(main())


def test_ticks_follow_the_injected_clock_exactly(make_client):
    clock = ManualClock()
    client = make_client(clock=clock)  # 10 ticks/s at time scale 10: one every 0.01 s
    token = new_trial(client)
    room = client.app.state.live.room(token)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        assert json.loads(ws.receive_text())["type"] == "state"
        first = recv_until(ws, lambda m: m["type"] == "tick")  # tick 1 on connecting
        assert _ticks(first) == [1]
        call(client, clock.advance, 0.095)  # instants 0.01 ... 0.09: ticks 2..10
        ticks = _ticks(recv_until(ws, lambda m: m.get("tick") == 10))
        assert ticks == list(range(2, 11)) and room.game.tick == 10
        call(client, clock.advance, 0.1)
        assert _ticks(recv_until(ws, lambda m: m.get("tick") == 20)) == list(range(11, 21))
        assert room.game.tick == 20


def test_a_paused_trial_does_not_tick_and_the_pause_limit_invalidates_it(make_client):
    clock = ManualClock()
    client = make_client(clock=clock, pause_limit=2.0)  # the sweeper looks every 0.5 s
    manager = client.app.state.live
    token = new_trial(client)
    room = manager.room(token)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, lambda m: m["type"] == "tick")
        call(client, clock.advance, 0.045)
        recv_until(ws, lambda m: m.get("tick") == 5)
    wait_status(client, token, "paused")
    call(client, clock.advance, 1.9)  # 190 ticks' time, but paused, and within the limit
    assert room.game.tick == 5 and str(room.status) == "paused"
    call(client, clock.advance, 0.6)  # past the limit at the sweeper's next look
    assert str(room.status) == "invalid"
    call(client, manager.writer.flush)
    status = client.get(f"/api/trials/{token}").json()
    assert (status["status"], status["tick"]) == ("invalid", 5)
    assert "pause limit" in status["status_reason"]


def test_an_unconnected_trial_expires_only_when_its_time_has_come(make_client):
    clock = ManualClock()
    client = make_client(clock=clock, pause_limit=4.0)
    token = new_trial(client)
    room = client.app.state.live.room(token)
    call(client, clock.advance, 3.9)
    assert str(room.status) == "pending"
    call(client, clock.advance, 1.2)
    assert str(room.status) == "invalid"
