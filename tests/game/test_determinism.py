"""Determinism, replay and robustness: same seed and timed inputs → the same trial, event for event."""

from __future__ import annotations

from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st

from app.game.engine import Game, replay
from app.game.headless import play_trial
from app.game.inputs import (
    Carry,
    Extinguish,
    Inquire,
    Instruct,
    Move,
    Search,
    SetAutonomy,
    SetRepair,
    ShutGas,
    Treat,
)
from app.game.scenario import generate_scenario
from app.game.scripted_human import ScriptedHuman
from app.game.settings import DEFAULT_SETTINGS

AUTONOMY = {"R1": 0.6, "R2": 0.3}


def _logs(game: Game):
    return game.relational_log, game.message_log, game.game_log, game.outcome


def _played_with_controls(seed: int) -> tuple[Game, dict]:
    game = Game(generate_scenario(seed, DEFAULT_SETTINGS), DEFAULT_SETTINGS, AUTONOMY, seed)
    human = ScriptedHuman(seed)
    views = {}
    while game.outcome is None:
        if game.tick == 400:
            game.set_autonomy("R1", 0.1)
        if game.tick == 600:
            game.set_repair("R2", {"seek_confirmation", "convey_uncertainty", "apology"})
        if game.tick in (500, 900):
            views[game.tick] = game.human_view()
        game.step(human.decide(game.human_view()))
    return game, views


def test_same_seed_and_inputs_give_the_identical_trial():
    a, _ = play_trial(5, AUTONOMY)
    b, _ = play_trial(5, AUTONOMY)
    assert _logs(a) == _logs(b)
    assert a.relational_log and a.game_log


def test_replay_reproduces_a_trial_with_mid_trial_controls_event_for_event():
    game, views = _played_with_controls(8)
    assert any(e.kind == "autonomy" for e in game.game_log)
    again, results = replay(8, DEFAULT_SETTINGS, AUTONOMY, game.inputs_by_tick())
    assert _logs(again) == _logs(game)
    assert [e for r in results for e in r.relational_events] == game.relational_log
    # crash recovery: replay to a tick and the participant sees exactly what they saw
    for tick, view in views.items():
        part, _ = replay(8, DEFAULT_SETTINGS, AUTONOMY, game.inputs_by_tick(), until_tick=tick)
        assert part.tick == tick and part.human_view() == view


def test_different_seeds_give_different_trials():
    a, _ = play_trial(1, AUTONOMY)
    b, _ = play_trial(2, AUTONOMY)
    assert a.scenario != b.scenario and a.relational_log != b.relational_log


def test_the_obey_draws_follow_the_game_seed():
    scenario = generate_scenario(3, DEFAULT_SETTINGS)

    def draws(seed):
        game = Game(scenario, DEFAULT_SETTINGS, {"R1": 0.5, "R2": 0.5}, seed)
        for tick in range(300):
            game.step([Instruct("R1", 1 + tick % 6)])
        return [e.data.get("draw") for e in game.game_log if e.kind == "instruction"]

    assert draws(1) == draws(1) and draws(1) != draws(2)


INPUTS = st.one_of(
    st.builds(Move, st.one_of(st.integers(0, 7), st.just("shelter"))),
    st.just(Search()),
    st.just(Treat()),
    st.just(ShutGas()),
    st.just(Extinguish()),
    st.just(Carry()),
    st.builds(Inquire, st.sampled_from(["R1", "R2", "R3"])),
    st.builds(Instruct, st.sampled_from(["R1", "R2"]), st.integers(0, 7)),
    st.builds(SetAutonomy, st.sampled_from(["R1", "R2"]), st.floats(0, 1)),
    st.builds(
        SetRepair,
        st.sampled_from(["R1", "R2"]),
        st.frozensets(st.sampled_from(["explanation", "seek_confirmation", "apology"])),
    ),
)


@hsettings(max_examples=25, deadline=None)
@given(
    st.integers(0, 1000),
    st.dictionaries(st.integers(1, 1500), st.lists(INPUTS, max_size=3), max_size=120),
)
def test_any_well_formed_inputs_keep_the_rules_and_replay_exactly(seed, inputs_by_tick):
    """Whatever is sent, nothing raises; robots never share a planned target; replay is exact."""
    game = Game(generate_scenario(seed, DEFAULT_SETTINGS), DEFAULT_SETTINGS, AUTONOMY, seed)
    while game.outcome is None and game.tick < 1500:
        game.step(inputs_by_tick.get(game.tick + 1, ()))
        r1, r2 = game.agents["R1"], game.agents["R2"]
        if r1.held is None and r2.held is None and isinstance(r1.task_building, int):
            assert r1.task_building != r2.task_building
        assert 0 <= game.n_delivered <= game.n_injured
        for name in ("H", "R1", "R2"):
            x, y = game.position(name)
            assert 0 <= x <= 100 and 0 <= y <= 100
    again, _ = replay(seed, DEFAULT_SETTINGS, AUTONOMY, inputs_by_tick, until_tick=game.tick)
    assert _logs(again) == _logs(game)
