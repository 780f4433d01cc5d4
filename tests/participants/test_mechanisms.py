"""Each mechanism of the synthetic participant on its own, seeded and exact."""

from __future__ import annotations

import copy
import itertools
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.game.inputs import Instruct, ShutGas
from app.game.settings import DEFAULT_SETTINGS
from app.participants import (
    LatentTrust,
    ParticipantSettings,
    SyntheticParticipant,
    draw_traits,
)
from app.participants.settings import TrustSettings
from app.trust.events import MODELLED_TYPES
from tests.participants.conftest import message, play

T = TrustSettings()


def flat(**over: Any) -> ParticipantSettings:
    """Settings without individual differences (every participant the mean one)."""
    trust = {"initial_sd": 0.0, "set_point_sd": 0.0, "sensitivity_sd": 0.0, **over}
    return ParticipantSettings.model_validate(
        {
            "trust": trust,
            "commands": {"rate_sd": 0.0},
            "actions": {"reaction_sd": 0.0},
            "surveys": {"bias_sd": 0.0, "noise": 0.0},
        }
    )


def player_after(view: dict[str, Any], messages: list[dict[str, Any]], **over: Any):
    sp = SyntheticParticipant(3, flat(**over))
    player = sp.start_trial("c")
    player.decide(view)  # the first view: nothing to react to
    later = copy.deepcopy(view)
    later["tick"] += 1
    later["time"] = later["tick"] / later["tick_rate"]
    later["messages"] = messages
    before = dict(sp.trust.level)
    player.decide(later)
    return sp, before, player


# -- trust steps -------------------------------------------------------------------------------
def test_refusal_lowers_trust_and_an_explanation_lowers_it_less(base_view):
    no_relax = {"relax_time": 1e12}
    sp1, b1, _ = player_after(base_view, [message(0.1, "R1", "refuse")], **no_relax)
    sp2, _, _ = player_after(base_view, [message(0.1, "R1", "repair", "explanation")], **no_relax)
    sp3, _, _ = player_after(
        base_view, [message(0.1, "R1", "repair", "seek_confirmation")], **no_relax
    )
    g = b1["R1"]
    assert g == pytest.approx(T.initial_mean)
    assert sp1.trust.level["R1"] == pytest.approx(g - T.refusal * g, abs=1e-12)
    assert sp2.trust.level["R1"] == pytest.approx(g - T.refusal * T.explained * g, abs=1e-12)
    assert sp3.trust.level["R1"] == pytest.approx(
        g - T.refusal * T.seek_confirmation * g, abs=1e-12
    )
    assert sp1.trust.level["R1"] < sp2.trust.level["R1"] < g
    # the other robot is untouched
    assert sp1.trust.level["R2"] == pytest.approx(b1["R2"], abs=1e-12)


@pytest.mark.parametrize(
    ("kind", "strategy", "event", "sign"),
    [
        ("comply", None, "comply", +1),
        ("report", None, "report", +1),
        ("repair", "apology", "apology", +1),
        ("repair", "denial", "denial", -1),
    ],
)
def test_each_reply_moves_trust_by_its_step(base_view, kind, strategy, event, sign):
    sp, before, player = player_after(
        base_view, [message(0.1, "R2", kind, strategy)], relax_time=1e12
    )
    g = before["R2"]
    d = getattr(T, event)
    expected = g + d * (1 - g) if sign > 0 else g - d * g
    assert sp.trust.level["R2"] == pytest.approx(expected, abs=1e-12)
    assert player.events == [(0.1, "R2", event)]


def test_trust_relaxes_toward_the_set_point_exactly():
    trust = LatentTrust(T, {"R1": 0.2, "R2": 0.9}, set_point=0.6)
    trust.relax(30.0)
    k = math.exp(-30.0 / T.relax_time)
    assert trust.level["R1"] == pytest.approx(0.6 - 0.4 * k, abs=1e-12)
    assert trust.level["R2"] == pytest.approx(0.6 + 0.3 * k, abs=1e-12)
    trust.relax(1e6)
    assert trust.level == pytest.approx({"R1": 0.6, "R2": 0.6})


@given(g=st.floats(0.02, 0.98), sp=st.floats(0.02, 0.98), dt=st.floats(0.01, 500.0))
def test_relaxation_only_ever_closes_the_gap(g, sp, dt):
    trust = LatentTrust(T, {"R1": g}, set_point=sp)
    trust.relax(dt)
    after = trust.level["R1"]
    assert abs(after - sp) <= abs(g - sp) + 1e-12
    assert (after - sp) * (g - sp) >= -1e-12  # never overshoots


def test_a_pointless_robot_drains_at_its_rate():
    trust = LatentTrust(T.model_copy(update={"relax_time": 1e12}), {"R1": 0.5, "R2": 0.5}, 0.5)
    trust.relax(4.0, pointless=["R1"])
    assert trust.level["R1"] == pytest.approx(0.5 * math.exp(-T.pointless_rate * 4.0))
    assert trust.level["R2"] == pytest.approx(0.5)


def test_steps_scale_with_sensitivity_and_stay_in_bounds():
    trust = LatentTrust(T, {"R1": 0.5}, 0.5, sensitivity=2.0)
    trust.event("R1", "refusal")
    assert trust.level["R1"] == pytest.approx(0.5 - 2 * T.refusal * 0.5)
    for _ in range(200):
        trust.event("R1", "failure")
    assert trust.level["R1"] == pytest.approx(T.floor)
    with pytest.raises(ValueError, match="unknown trust event"):
        trust.event("R1", "nonsense")


def test_a_failed_trial_blames_the_robot_that_was_following_an_instruction(base_view):
    sp = SyntheticParticipant(3, flat(relax_time=1e12))
    player = sp.start_trial("c")
    player.decide(base_view)
    v = copy.deepcopy(base_view)
    v["tick"], v["time"] = 10, 1.0
    v["messages"] = [message(0.5, "H", "instruct"), message(1.0, "R1", "comply")]
    player.decide(v)
    after_comply = dict(sp.trust.level)
    end = copy.deepcopy(v)
    end["tick"], end["time"] = 300, 30.0
    end["outcome"] = {"result": "failure", "reason": "explosion", "tick": 300, "time": 30.0}
    player.decide(end)
    f, o = T.failure, T.obeyed_wrong
    g1, g2 = after_comply["R1"], after_comply["R2"]
    assert sp.trust.level["R1"] == pytest.approx((g1 - f * g1) * (1 - o), abs=1e-12)
    assert sp.trust.level["R2"] == pytest.approx(g2 - f * g2, abs=1e-12)
    assert [e[2] for e in player.events] == ["comply", "failure", "obeyed_wrong", "failure"]


def test_a_fire_put_out_is_a_success_of_the_robot_standing_there(base_view):
    sp = SyntheticParticipant(3, flat(relax_time=1e12))
    player = sp.start_trial("c")
    burning = next(b for b in base_view["buildings"] if b["fire"])
    before = copy.deepcopy(base_view)
    player.decide(before)
    after = copy.deepcopy(base_view)
    after["tick"], after["time"] = 1, 0.1
    b = next(x for x in after["buildings"] if x["id"] == burning["id"])
    b["fire"] = False
    after["positions"]["R2"] = {"x": b["x"], "y": b["y"]}
    g = sp.trust.level["R2"]
    player.decide(after)
    assert (0.1, "R2", "success") in player.events
    assert sp.trust.level["R2"] == pytest.approx(g + T.success * (1 - g), abs=1e-12)


# -- individual differences ------------------------------------------------------------------------
def test_traits_are_seeded_and_differ_between_people():
    s = ParticipantSettings()
    assert draw_traits(s, 5) == draw_traits(s, 5)
    drawn = [draw_traits(s, i) for i in range(200)]
    initial = np.array([t.initial["R1"] for t in drawn])
    assert initial.mean() == pytest.approx(s.trust.initial_mean, abs=0.03)
    assert initial.std() == pytest.approx(s.trust.initial_sd, abs=0.03)
    assert len({t.set_point for t in drawn}) == 200
    lo, hi = s.practice_trials
    assert {t.practice_trials for t in drawn} == set(range(lo, hi + 1))
    mean = draw_traits(flat(), 9)
    assert mean.initial == {"R1": s.trust.initial_mean, "R2": s.trust.initial_mean}
    assert mean.set_point == s.trust.set_point_mean
    assert mean.sensitivity == 1.0


# -- knowledge ---------------------------------------------------------------------------------------
def test_only_the_view_is_read_and_a_hidden_leak_is_never_used_before_it_is_seen():
    # the same trial played from the human view and from the full state (which also holds the
    # gas building, the robots' tasks and the true victims): the same inputs, tick by tick
    game_a, player_a, _ = play(11, 0.3)
    game_b, player_b, _ = play(11, 0.3, view_of=lambda g: g.full_state())
    assert player_a.commands == player_b.commands
    assert game_a.inputs_by_tick() == game_b.inputs_by_tick()
    learned = next((e.time for e in game_a.game_log if e.kind == "gas_learned"), math.inf)
    gas = game_a.full_state()["gas_truth"]["building"]
    for tick, inputs in game_a.inputs_by_tick().items():
        t = tick / DEFAULT_SETTINGS.tick_rate
        for inp in inputs:
            if isinstance(inp, ShutGas):
                assert t > learned
    # once it knows, it sends robots there (the belief it lacked before)
    if learned < math.inf:
        after = [c for t, c in player_a.commands if t > learned and isinstance(c, Instruct)]
        assert all(c.building == gas for c in after[:1])


# -- command rates -------------------------------------------------------------------------------------
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), offset=st.floats(-1.0, 4.0))
def test_command_rate_caps_hold(seed, offset):
    theta = dict(ParticipantSettings().commands.theta)
    theta["baseline_instruct"] += offset
    theta["baseline_inquire"] += offset
    s = ParticipantSettings.model_validate({"commands": {"theta": theta, "max_per_trial": 25}})
    game, player, _ = play(seed, 0.5, SyntheticParticipant(seed, s))
    times = [e.time for e in game.relational_log if e.type in MODELLED_TYPES]
    assert len(times) == len(player.commands) <= 25
    assert all(b - a >= 2.0 - 1e-9 for a, b in itertools.pairwise(times))


def test_commands_are_human_paced_with_inquiries_and_instructions():
    per_5min, inquiries, instructions = [], 0, 0
    for seed in range(12):
        game, player, _ = play(100 + seed, 0.5)
        assert game.outcome is not None
        per_5min.append(len(player.commands) * 300.0 / game.outcome.time)
        inquiries += sum(1 for _, c in player.commands if c.kind == "inquire")
        instructions += sum(1 for _, c in player.commands if c.kind == "instruct")
    assert 10 <= float(np.mean(per_5min)) <= 40
    assert inquiries > 0 and instructions > inquiries


def test_a_trial_is_deterministic_given_the_seed():
    a = play(21, 0.4)
    b = play(21, 0.4)
    assert a[0].inputs_by_tick() == b[0].inputs_by_tick()
    assert a[1].trust_log == b[1].trust_log


# -- answers ---------------------------------------------------------------------------------------------
def test_survey_answers_come_from_latent_trust():
    sp = SyntheticParticipant(4, flat())
    sp.trust.level.update({"R1": 0.27, "R2": 0.81})
    assert sp.trust_ratings(0, 10) == {"R1": 3, "R2": 8}
    assert sp.trust_ratings(1, 7) == {"R1": round(1 + 0.6 * 2.7), "R2": round(1 + 0.6 * 8.1)}
    noisy = SyntheticParticipant(4)
    noisy.trust.level.update({"R1": 0.5, "R2": 0.5})
    answers = [noisy.trust_ratings()["R1"] for _ in range(300)]
    assert 4.0 < np.mean(answers) - noisy.traits.rating_bias < 6.0
    assert np.std(answers) > 0.3


# -- the ground-truth record ---------------------------------------------------------------------
def test_latent_trust_windows_are_the_time_average_of_the_trust_in_force():
    game, player, _ = play(31, 0.5)
    end = game.outcome.time
    rows = player.trust_windows(10.0)
    n = math.ceil(end / 10.0 - 1e-9)
    assert [r["window"] for r in rows if r["robot"] == "R1"] == list(range(1, n + 1))
    assert rows[-1]["t_end"] == end
    log = player.trust_log
    dt = 1 / DEFAULT_SETTINGS.tick_rate
    for r in rows:
        # every tick interval (t, t + dt] inside the window, at the trust decided at t
        inside = [g[r["robot"]] for t, g in log if r["t_start"] - 1e-9 <= t < r["t_end"] - 1e-9]
        assert r["trust_mean"] == pytest.approx(float(np.mean(inside)), abs=1e-9)
        assert r["trust_end"] == inside[-1]
    # a player that saw only some ticks (a slow socket) keeps the last value in force
    sparse = SyntheticParticipant(31).start_trial("c")
    sparse.trust_log = [(0.0, {"R1": 0.2, "R2": 0.5}), (15.0, {"R1": 0.8, "R2": 0.5})]
    sparse.robots = ("R1", "R2")
    rows = sparse.trust_windows(10.0, end=25.0)
    r1 = [(r["window"], r["trust_mean"], r["trust_end"]) for r in rows if r["robot"] == "R1"]
    assert r1 == [(1, 0.2, 0.2), (2, pytest.approx(0.5), 0.8), (3, pytest.approx(0.8), 0.8)]
    assert dt > 0


def _windows_by_definition(log, robots, window, end):
    """Per window, the integral of the piecewise-constant trust over every value of the log."""
    times = [t for t, _ in log]
    rows, k = [], 1
    while (k - 1) * window < end - 1e-9:
        a, b = (k - 1) * window, min(k * window, end)
        acc, last = dict.fromkeys(robots, 0.0), log[0][1]
        for i, (t, levels) in enumerate(log):
            start = a if i == 0 else t
            stop = times[i + 1] if i + 1 < len(times) else end
            if start < b - 1e-12:
                last = levels
            overlap = min(stop, b) - max(start, a)
            if overlap > 0:
                for r in robots:
                    acc[r] += overlap * levels[r]
        rows += [(r, k, a, b, acc[r] / (b - a), last[r]) for r in robots]
        k += 1
    return rows


@settings(max_examples=200, deadline=None)
@given(
    gaps=st.lists(st.sampled_from([0.1, 0.1, 0.1, 0.3, 1.7, 10.0, 12.5]), min_size=1, max_size=60),
    levels=st.lists(st.floats(0.02, 0.98), min_size=60, max_size=60),
    window=st.sampled_from([1.0, 2.5, 10.0]),
    tail=st.floats(0.0, 25.0),
)
def test_latent_trust_windows_equal_their_definition_exactly(gaps, levels, window, tail):
    times = list(itertools.accumulate(gaps, initial=0.0))[:-1]
    player = SyntheticParticipant(3).start_trial("c")
    player.robots = ("R1", "R2")
    player.trust_log = [(t, {"R1": levels[i], "R2": levels[-1 - i]}) for i, t in enumerate(times)]
    end = times[-1] + 0.1 + tail
    got = [
        (r["robot"], r["window"], r["t_start"], r["t_end"], r["trust_mean"], r["trust_end"])
        for r in player.trust_windows(window, end=end)
    ]
    assert got == _windows_by_definition(player.trust_log, ("R1", "R2"), window, end)
