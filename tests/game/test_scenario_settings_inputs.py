"""Settings validation, scenario generation (properties over seeds), input parsing."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st
from pydantic import ValidationError

from app.game.inputs import (
    CONTROL_INPUTS,
    FIELD_MEANINGS,
    HUMAN_INPUTS,
    MAX_BUILDING_ID,
    Abandon,
    Carry,
    Extinguish,
    InputError,
    Inquire,
    Instruct,
    Move,
    NotAParticipantInput,
    Present,
    Search,
    SetAutonomy,
    SetRepair,
    ShutGas,
    Treat,
    parse_input,
    parse_participant_input,
    repair_strategies,
    restore_input,
)
from app.game.scenario import generate_scenario
from app.game.settings import DEFAULT_SETTINGS, GameSettings


def test_defaults_are_the_spec_numbers():
    s = GameSettings()
    assert (s.map_size, s.n_buildings, s.building_size, s.building_gap) == (100, 6, 10, 5)
    assert (s.fires_min, s.fires_max) == (2, 3)
    assert (s.injured_min, s.injured_max, s.uninjured_min, s.uninjured_max) == (3, 6, 0, 4)
    assert s.max_victims_per_building == 3
    assert (s.human_speed, s.robot_speed, s.robot_carry_speed) == (5, 7, 4)
    assert (s.extinguish_duration, s.search_duration, s.treat_duration, s.shut_gas_duration) == (
        8,
        5,
        8,
        6,
    )
    assert (s.reply_delay, s.resend_window) == (1, 15)
    assert (s.explosion_time_min, s.explosion_time_max) == (150, 240)
    assert (s.gas_replan_density, s.gas_safety_margin) == (0.5, 20)
    assert (s.tick_rate, s.time_limit) == (10, 300)


def test_settings_are_frozen_and_refuse_bad_values():
    with pytest.raises(ValidationError):
        DEFAULT_SETTINGS.time_limit = 10  # type: ignore[misc]
    with pytest.raises(ValidationError, match=r"fires_min .* must not exceed fires_max"):
        GameSettings(fires_min=4, fires_max=3)
    with pytest.raises(ValidationError, match="greater than 0"):
        GameSettings(robot_speed=-1)
    with pytest.raises(ValidationError, match="Extra inputs"):
        GameSettings(speed=3)
    with pytest.raises(ValidationError, match="do not fit"):
        GameSettings(n_buildings=30)
    with pytest.raises(ValidationError, match="victims do not fit"):
        GameSettings(n_buildings=2, fires_max=2, injured_max=6, uninjured_max=4)


def test_durations_become_ticks():
    s = GameSettings(tick_rate=20)
    assert s.ticks(8.0) == 160 and s.ticks(0.01) == 1 and s.ticks(0) == 0
    assert s.time_limit_ticks == 6000


@hsettings(max_examples=60, deadline=None)
@given(st.integers(min_value=0, max_value=2**32 - 1))
def test_scenarios_follow_the_world_rules(seed):
    s = DEFAULT_SETTINGS
    sc = generate_scenario(seed, s)
    assert len(sc.buildings) == 6 and [b.id for b in sc.buildings] == [1, 2, 3, 4, 5, 6]
    squares = [sc.shelter] + [(b.x, b.y) for b in sc.buildings]
    for x, y in squares:
        assert 5 <= x <= 95 and 5 <= y <= 95
    for i, (x1, y1) in enumerate(squares):
        for x2, y2 in squares[i + 1 :]:
            assert max(abs(x1 - x2), abs(y1 - y2)) >= 15  # 10 m squares at least 5 m apart
    assert 2 <= sum(b.fire for b in sc.buildings) <= 3
    injured = sum(v.injured for v in sc.victims)
    assert 3 <= injured <= 6 and 0 <= len(sc.victims) - injured <= 4
    assert all(len(b.victims) <= 3 for b in sc.buildings)
    assert sorted(v for b in sc.buildings for v in b.victims) == [v.id for v in sc.victims]
    assert 1 <= sc.gas_building <= 6
    assert 150 <= sc.explosion_time <= 240


@hsettings(max_examples=30, deadline=None)
@given(st.integers(0, 10**9), st.integers(0, 10**9))
def test_the_same_seed_gives_the_same_scenario_and_another_a_different_one(a, b):
    assert generate_scenario(a, DEFAULT_SETTINGS) == generate_scenario(a, DEFAULT_SETTINGS)
    if a != b:
        assert generate_scenario(a, DEFAULT_SETTINGS) != generate_scenario(b, DEFAULT_SETTINGS)


def test_seeds_cover_the_scenario_space():
    scenarios = [generate_scenario(seed, DEFAULT_SETTINGS) for seed in range(200)]
    assert {sc.gas_building for sc in scenarios} == set(range(1, 7))
    assert {sum(b.fire for b in sc.buildings) for sc in scenarios} == {2, 3}
    assert {sum(v.injured for v in sc.victims) for sc in scenarios} == {3, 4, 5, 6}


ALL_INPUTS = [
    Move(3),
    Move("shelter"),
    Search(),
    Treat(),
    ShutGas(),
    Extinguish(),
    Carry(),
    Inquire("R1"),
    Instruct("R2", 5),
    SetAutonomy("R1", 0.25),
    SetRepair("R2", frozenset({"apology", "explanation"})),
    Present(),
    Abandon(),
]


@pytest.mark.parametrize("inp", ALL_INPUTS, ids=lambda i: i.kind)
def test_inputs_round_trip_through_dicts(inp):
    assert parse_input(inp.to_dict()) == inp


def test_every_input_class_is_in_the_round_trip_and_every_field_has_a_meaning():
    assert {type(i) for i in ALL_INPUTS} == set(HUMAN_INPUTS) | set(CONTROL_INPUTS)
    for cls in (*HUMAN_INPUTS, *CONTROL_INPUTS):
        for f in dataclasses.fields(cls):
            assert f.name == "kind" or f.name in FIELD_MEANINGS, (cls, f.name)


@given(st.integers(-(10**6), 10**6), st.sampled_from(["R1", "R2", "R9"]))
def test_instruct_round_trips_for_any_building_number_and_refuses_the_rest(building, robot):
    data = {"kind": "instruct", "robot": robot, "building": building}
    if 0 <= building <= MAX_BUILDING_ID:
        assert parse_input(data) == Instruct(robot, building)
        assert parse_participant_input(data) == Instruct(robot, building)
    else:
        with pytest.raises(InputError, match="building must be a building number from 0 to 999"):
            parse_input(data)


@pytest.mark.parametrize("inp", [i for i in ALL_INPUTS if isinstance(i, CONTROL_INPUTS)])
def test_a_control_input_is_not_a_participant_input(inp):
    with pytest.raises(NotAParticipantInput, match=f"'{inp.kind}' is not a participant input"):
        parse_participant_input(inp.to_dict())


def test_a_participant_parse_names_only_participant_kinds():
    with pytest.raises(InputError) as exc:
        parse_participant_input({"kind": "fly"})
    assert "set_autonomy" not in str(exc.value) and "'move'" in str(exc.value)


def test_repair_strategies_refuses_unknown_names():
    assert repair_strategies(["apology", "apology"]) == frozenset({"apology"})
    with pytest.raises(InputError, match=r"unknown repair strateg\(ies\) \['bribe'\]"):
        repair_strategies(["apology", "bribe"])


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ([], "must be an object"),
        ({"kind": "fly"}, "unknown input kind"),
        ({"kind": "move"}, "missing field"),
        ({"kind": "search", "x": 1}, "unexpected field"),
        ({"kind": "move", "target": "3"}, "target must be a building number .* got '3'"),
        ({"kind": "move", "target": 2.0}, "target must be a building number .* got 2.0"),
        ({"kind": "move", "target": 1000}, "target must be a building number from 0 to 999"),
        ({"kind": "instruct", "robot": "R1", "building": True}, "building number .* got True"),
        ({"kind": "inquire", "robot": 1}, "robot must be"),
        ({"kind": "inquire", "robot": "R1\x00"}, "robot must be"),
        ({"kind": "inquire", "robot": "R" * 200}, r"got 'RRRR.*\.\.\.$"),
        ({"kind": "set_autonomy", "robot": "R1", "level": "high"}, "must be a number"),
        ({"kind": "set_autonomy", "robot": "R1", "level": True}, "must be a number"),
        ({"kind": "set_repair", "robot": "R1", "strategies": ["bribe"]}, "unknown repair"),
        ({"kind": "set_repair", "robot": "R1", "strategies": "apology"}, "must be a list"),
        ({"kind": "set_repair", "robot": "R1", "strategies": [1]}, "must be a list"),
    ],
)
def test_malformed_inputs_are_refused_clearly(data, message):
    with pytest.raises(InputError, match=message):
        parse_input(data)


@pytest.mark.parametrize("inp", ALL_INPUTS, ids=lambda i: i.kind)
def test_a_logged_input_restores_as_parsed(inp):
    assert restore_input(inp.to_dict()) == inp


def test_a_logged_input_the_schema_refuses_restores_as_recorded():
    """A replay repeats what was applied, even an input past today's limits."""
    assert restore_input({"kind": "move", "target": 2**64}) == Move(2**64)
    assert restore_input({"kind": "inquire", "robot": "R1\x00"}) == Inquire("R1\x00")
    for data, message in [
        ({"kind": "fly"}, "unknown input kind"),
        ({"kind": ["move"]}, "unknown input kind"),
        ({"kind": "move", "target": 2**64, "x": 1}, "unexpected field"),
        ({"kind": "instruct", "building": 2**64}, "missing field"),
        ([], "must be an object"),
    ]:
        with pytest.raises(InputError, match=message):
            restore_input(data)
