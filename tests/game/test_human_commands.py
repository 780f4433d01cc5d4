"""The synthetic humans' shared command sampling (`CommandSampler`) and pace (`Pace`)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.game.human_commands import TAKEN_FOR, CommandSampler
from app.game.human_play import Pace, heading_for, needs_nobody
from app.game.inputs import Inquire, Instruct
from app.game.scripted_human import DEFAULT_THETA, ScriptedHuman, theta_vector
from app.participants import SyntheticParticipant
from app.participants.settings import PARTICIPANT_THETA
from app.trust.statistics import STATISTIC_NAMES

THETA = [PARTICIPANT_THETA[n] for n in STATISTIC_NAMES]


def _message(t: float, sender: str, receiver: str, kind: str) -> dict:
    return {"time": t, "sender": sender, "receiver": receiver, "type": kind, "weight": 1.0}


def test_one_draw_decides_whether_and_a_second_which_exactly_as_the_hazard_says():
    trust = {"R1": 0.3, "R2": 0.7}
    sampler = CommandSampler(THETA, ("R1", "R2"), np.random.default_rng(5))
    sampler.read([_message(1.0, "H", "R1", "instruct"), _message(1.5, "R1", "H", "comply")])
    reference = np.random.default_rng(5)
    dt, t = 0.1, 2.0
    for _ in range(3000):
        # the hazard from the definition: exp(theta . S_d) over the tracker's statistics
        stats = sampler.tracker.statistics(trust)
        rates = [math.exp(sum(a * b for a, b in zip(THETA, row, strict=True))) for row in stats]
        p = -math.expm1(-dt * sum(rates))
        command = sampler.sample(t, dt, trust, lambda robot: 3)
        u = reference.random()
        if u >= p:
            assert command is None
        else:
            pick = reference.random() * sum(rates)
            index = int(np.searchsorted(np.cumsum(rates), pick, side="right"))
            _, robot, kind = sampler.tracker.dyads[min(index, len(rates) - 1)]
            assert (command.robot, command.kind) == (robot, kind)
            assert command == (Inquire(robot) if kind == "inquire" else Instruct(robot, 3))
            assert sampler.commands[-1] == (t, command)
        t += dt
    assert 30 < len(sampler.commands) < 300  # rates of a person, not zero


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), gap=st.floats(0.5, 5.0), cap=st.integers(1, 30))
def test_the_caps_hold_and_a_capped_interval_draws_nothing(seed, gap, cap):
    sampler = CommandSampler(
        [0.5, 0.5, 0.0, 0.0, 0.0, 0.0], ("R1", "R2"), np.random.default_rng(seed),
        min_gap=gap, max_commands=cap,
    )  # fmt: skip
    draws = 0
    state = sampler.rng.bit_generator.state
    for k in range(3000):
        t = k * 0.1
        command = sampler.sample(t, 0.1, {"R1": 0.5, "R2": 0.5}, lambda robot: 1)
        new_state = sampler.rng.bit_generator.state
        draws += new_state != state
        state = new_state
    applies = [t + 0.1 for t, _ in sampler.commands]
    assert len(applies) == cap  # a hazard of ~3.3/s reaches any cap in 300 s
    assert all(b - a >= gap - 1e-9 for a, b in itertools.pairwise(applies))
    assert draws < 3000  # capped intervals consumed no random numbers
    assert command is None


def test_a_building_sent_to_one_robot_is_taken_for_the_other_for_a_while():
    sampler = CommandSampler([5.0, 5.0, 0.0, 0.0, 0.0, 0.0], ("R1", "R2"), np.random.default_rng(0))
    t = 0.0
    while not any(c.kind == "instruct" for _, c in sampler.commands):
        sampler.sample(t, 0.1, {"R1": 0.5, "R2": 0.5}, lambda robot: 4)
        t += 0.1
    when, command = next((w, c) for w, c in sampler.commands if c.kind == "instruct")
    other = "R2" if command.robot == "R1" else "R1"
    assert sampler.taken(other, when + TAKEN_FOR - 0.1) == {4}
    assert sampler.taken(command.robot, when + 1.0) == set()
    assert sampler.taken(other, when + TAKEN_FOR) == set()


def test_pace_draws_a_reaction_only_on_becoming_idle_and_a_command_costs_time():
    pace = Pace(np.random.default_rng(3), reaction_time=2.0, command_cost=1.0)
    moving = {"action": "moving", "location": None, "target": 2}
    idle = {"action": "idle", "location": 2, "target": None}
    pace.see(idle, 0.0)  # the first view: no reaction yet
    assert pace.ready(0.0)
    pace.see(moving, 1.0)
    assert pace.ready(1.0)
    pace.see(idle, 5.0)
    delay = float(np.random.default_rng(3).exponential(2.0))
    assert pace.ready_at == 5.0 + delay
    pace.see(idle, 5.1)  # the same state: no new draw
    assert pace.ready_at == 5.0 + delay
    pace.commanded(5.0 + delay)
    assert pace.ready_at == 6.0 + delay and not pace.ready(5.5 + delay)


def test_heading_for_is_where_an_agent_stands_or_the_first_building_ahead():
    b1 = {"id": 1, "x": 10.0, "y": 0.0, "searched": True, "fire": False, "victims": []}
    b2 = {"id": 2, "x": 20.0, "y": 0.3, "searched": False, "fire": False, "victims": None}
    assert heading_for([b2, b1], (0.0, 0.0), (-1.0, 0.0)) is b2  # first in the view's order
    assert heading_for([b1, b2], (0.0, 0.0), (1.0, 0.0)) is None  # moving away from both
    assert heading_for([b1, b2], (10.0, 0.0), (10.0, 0.0)) is b1  # standing there
    assert needs_nobody(b1) and not needs_nobody(b1, gas=1) and not needs_nobody(b2)


@pytest.mark.parametrize("human", ["scripted", "participant"])
def test_both_synthetic_humans_send_their_commands_through_the_sampler(human):
    from app.game.headless import play_trial
    from tests.participants.conftest import play

    if human == "scripted":
        game, h = play_trial(4, {"R1": 0.5, "R2": 0.5}, human=ScriptedHuman(4))
    else:
        game, h, _ = play(4, 0.5, SyntheticParticipant(4))
    assert isinstance(h.sampler, CommandSampler)
    assert h.commands is h.sampler.commands and h.tracker is h.sampler.tracker
    sent = [(round(t + 0.1, 6), c.robot, c.kind) for t, c in h.commands]
    logged = [(e.time, e.receiver, e.type) for e in game.relational_log if e.sender == "H"]
    assert sent == logged and sent
    expected = theta_vector(DEFAULT_THETA) if human == "scripted" else THETA
    assert list(h.sampler.theta) == list(expected)
