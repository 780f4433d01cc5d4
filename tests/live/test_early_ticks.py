"""A participant's input runs its trial's next tick at the clock's next slot (about 10 ms), not
at the trial's own slot up to a period later; the trial then skips its own slot once, so it
still takes one tick per period and is never more than one tick ahead of its schedule."""

from __future__ import annotations

import asyncio
import json
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from app.data.models import TrialStatus
from app.live.metrics import LiveMetrics
from app.live.rooms.clock import ManualClock, TickClock
from tests.live.conftest import call, new_trial, recv_until, send_input

PERIOD, PHASES = 0.1, 10
SLOT = PERIOD / PHASES


class Room:
    """What the clock sees of a trial room: an id, a status, and a step that applies what
    waits (here: the arrival times of inputs)."""

    def __init__(self, trial_id: int) -> None:
        self.trial_id = trial_id
        self.status = TrialStatus.RUNNING
        self.failed = False
        self.waiting: list[float] = []
        self.steps: list[float] = []
        self.waits: list[tuple[float, float]] = []  # (arrival, applied)

    def step(self, batch, t: float) -> None:
        t = round(t, 6)  # the clock's instants are sums of floats
        self.steps.append(t)
        self.waits += [(a, t) for a in self.waiting]
        self.waiting = []


def _run(arrivals: dict[int, list[float]], until: float, n_rooms: int = 3):
    clock = ManualClock()
    tick_clock = TickClock(PERIOD, metrics=LiveMetrics(), submit=lambda b: None, clock=clock,
                           phases=PHASES)  # fmt: skip
    rooms = [Room(i) for i in range(n_rooms)]
    events = sorted((t, r) for r, times in arrivals.items() for t in times)

    async def main() -> None:
        for room in rooms:
            tick_clock.add(room)  # rooms 0, 1, 2 in slots 0, 1, 2
        tick_clock.start()
        await asyncio.sleep(0)
        for t, r in events:
            await clock.advance(t - clock.now())
            rooms[r].waiting.append(t)
            tick_clock.expedite(rooms[r])
        await clock.advance(until - clock.now())
        await tick_clock.stop()

    asyncio.run(main())
    return rooms, tick_clock


def _own_instants(slot: int, until: float) -> list[float]:
    return [round(k * PERIOD + slot * SLOT, 6) for k in range(int(until / PERIOD) + 2)
            if k * PERIOD + slot * SLOT <= until + 1e-9]  # fmt: skip


arrival_ms = st.lists(st.integers(0, 1999), max_size=25).map(
    lambda ms: sorted({m + 0.5 for m in ms})  # between slot instants: no tie with a slot
)


@settings(max_examples=60, deadline=None)
@given(arrival_ms, arrival_ms)
def test_every_room_keeps_one_tick_per_period_and_inputs_wait_about_one_slot(a0, a1):
    until = 1.995  # no instant near the end (the clock's instants are sums of floats)
    rooms, _ = _run({0: [a / 1000 for a in a0], 1: [a / 1000 for a in a1]}, until)
    for room in rooms:
        own = _own_instants(room.trial_id, until)
        # never more than one tick ahead of the room's own schedule, never behind it
        for k, t in enumerate(room.steps):
            on_schedule = sum(1 for s in own if s <= t + 1e-9)
            assert k + 1 - on_schedule in (0, 1), (room.trial_id, k, t)
        assert len(room.steps) - len(own) in (0, 1)
        # consecutive ticks: at least one slot apart, at most two periods
        gaps = [b - a for a, b in zip(room.steps, room.steps[1:], strict=False)]
        assert all(SLOT - 1e-9 <= g <= 2 * PERIOD + 1e-9 for g in gaps)
        # each input is applied at the next slot instant unless the room is ahead already,
        # then at the room's own instant
        for arrival, applied in room.waits:
            assert applied > arrival
            done_before = sum(1 for t in room.steps if t < arrival)
            on_schedule = sum(1 for s in own if s < arrival)
            if done_before == on_schedule:  # not ahead: the next instant
                assert applied - arrival <= SLOT + 1e-9
            else:
                assert applied == min(s for s in own if s > arrival)
    assert rooms[2].steps == _own_instants(2, until)  # no inputs: exactly its own slot


def test_an_input_just_after_a_tick_is_applied_one_slot_later_and_the_own_slot_skipped():
    rooms, tick_clock = _run({1: [0.0115]}, until=0.35)
    steps = rooms[1].steps
    # own slot at 0.01, 0.11, 0.21, 0.31; the input at 0.0115 runs at 0.02, 0.11 is skipped
    assert steps == [0.01, 0.02, 0.21, 0.31]
    assert rooms[1].waits == [(0.0115, rooms[1].steps[1])]
    assert tick_clock.metrics.early_ticks == 1
    assert math.isclose(rooms[0].steps[1], 0.1)  # the other rooms keep theirs


def test_over_the_websocket_an_input_is_acked_one_slot_after_it_arrives(make_client, query):
    clock = ManualClock()
    client = make_client(clock=clock, time_scale=1.0)  # 10 ticks/s: slots 10 ms apart
    token = new_trial(client)
    room = client.app.state.live.room(token)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, lambda m: m["type"] == "tick")  # tick 1, on connecting
        call(client, clock.advance, 0.0005)  # just after the room's own instant
        send_input(ws, 1, {"kind": "inquire", "robot": "R1"})
        while not room.pending:  # the message crosses the test client's portal
            call(client, asyncio.sleep, 0)
        call(client, clock.advance, SLOT)  # one slot, not a period
        ack = recv_until(ws, lambda m: m["type"] == "ack")[-1]
        assert ack["seq"] == 1 and ack["tick"] == 2
        call(client, clock.advance, PERIOD - SLOT)  # its own instant (0.1) passes it over
        assert room.game.tick == 2
        call(client, clock.advance, PERIOD)  # the next one steps it again
        assert room.game.tick == 3
        recv_until(ws, lambda m: m.get("tick") == 3)
    (trial_id,) = query("select id from trials where token = :t", t=token)[0]
    assert query("select tick from trial_inputs where trial_id = :i", i=trial_id) == [(2,)]


def test_early_input_ticks_can_be_turned_off(make_client):
    clock = ManualClock()
    client = make_client(clock=clock, time_scale=1.0, early_input_ticks=False)
    token = new_trial(client)
    room = client.app.state.live.room(token)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, lambda m: m["type"] == "tick")
        call(client, clock.advance, 0.0005)
        send_input(ws, 1, {"kind": "inquire", "robot": "R1"})
        while not room.pending:
            call(client, asyncio.sleep, 0)
        call(client, clock.advance, PERIOD - 0.002)
        assert room.game.tick == 1 and room.pending  # it waits for the room's own instant
        call(client, clock.advance, 0.002)
        ack = recv_until(ws, lambda m: m["type"] == "ack")[-1]
        assert ack["tick"] == 2 and json.dumps(ack)
