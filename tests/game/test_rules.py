"""Every rule of SPEC §1 on hand-made scenarios, including the ones that must refuse."""

from __future__ import annotations

import math

import pytest

from app.game.engine import Game
from app.game.inputs import Carry, Extinguish, Inquire, Instruct, Move, Search, ShutGas, Treat
from tests.game.conftest import events_of, make_scenario, run_until

# shelter (10, 10); B1 20 m north, quiet, 2 injured + 1 uninjured; B2, B3 far and burning;
# B4 holds the gas. Both robots first go and put out B2 and B3, leaving B1 to the human.
SCENARIO_A = make_scenario(
    buildings=[(10, 30, False), (90, 10, True), (90, 90, True), (50, 90, False)],
    victims=[(1, True), (1, True), (1, False)],
    gas_building=4,
    explosion_time=250.0,
)


def game_a(settings, autonomy=0.5, scenario=SCENARIO_A) -> Game:
    return Game(scenario, settings, {"R1": autonomy, "R2": autonomy}, seed=7)


def rejections(game: Game) -> list[str]:
    return [e.data["reason"] for e in events_of(game, "rejected")]


def test_human_moves_in_a_straight_line_at_human_speed(settings):
    game = game_a(settings)
    game.step([Move(1)])  # tick 1
    for _ in range(30):
        game.step()
    assert game.position("H") == pytest.approx((10.0, 25.0))  # 15 m in 3 s at 5 m/s
    run_until(game, lambda g, r: any(e.kind == "arrive" and e.actor == "H" for e in r.game_events))
    assert game.tick == 1 + 40 and game.human.location == 1


def test_robots_move_at_robot_speed_and_take_different_fires(settings):
    game = game_a(settings)
    game.step()
    plans = {e.actor: e.data for e in events_of(game, "robot_plan")}
    assert plans == {
        "R1": {"task": "extinguish", "target": 2},
        "R2": {"task": "extinguish", "target": 3},
    }
    arrive = run_until(
        game, lambda g, r: any(e.actor == "R1" for e in r.game_events if e.kind == "arrive")
    )
    assert arrive.tick == 1 + math.ceil(80 / 7 * 10)
    started = [e for e in arrive.game_events if e.kind == "subtask_start"]
    assert started[0].data == {"task": "extinguish", "building": 2, "duration": 8.0}


def test_a_burning_entrance_blocks_the_human(settings):
    game = game_a(settings)
    game.step([Move(2)])
    run_until(game, lambda g, r: g.human.location == 2)
    assert game.fire[2]
    for inp in (Search(), Treat(), ShutGas()):
        game.step([inp])
    assert rejections(game) == ["The entrance of Building 2 is blocked by fire."] * 3
    assert not events_of(game, "subtask_start", "H") and not game.searched[2]


def test_the_human_cannot_extinguish_or_carry(settings):
    game = game_a(settings)
    game.step([Extinguish(), Carry()])
    assert rejections(game) == [
        "Only robots can put out fires.",
        "Only robots can carry victims to the shelter.",
    ]


def test_sub_tasks_need_the_human_at_a_building_and_not_busy(settings):
    game = game_a(settings)
    game.step([Search()])
    game.step([Move(1)])
    game.step([Search()])
    assert rejections(game) == [
        "You must be at a building to do that (you are at the shelter).",
        "You must be at a building to do that (you are on the way).",
    ]
    run_until(game, lambda g, r: g.human.location == 1)
    game.step([Treat()])  # not searched yet
    game.step([Search()])
    game.step([Move(2)])  # busy searching
    game.step([Search()])
    assert rejections(game)[2:] == [
        "Building 1 has not been searched yet.",
        "You are busy (search).",
        "You are busy (search).",
    ]


def test_search_treat_then_robots_carry_treated_victims_only(settings):
    game = game_a(settings)
    game.step([Move(1)])
    run_until(game, lambda g, r: g.human.location == 1)
    game.step([Search()])
    done = run_until(game, lambda g, r: any(e.kind == "victims_revealed" for e in r.game_events))
    assert done.tick - events_of(game, "subtask_start", "H")[0].tick == 50  # 5 s
    assert [game.victim_state[v] for v in (1, 2, 3)] == ["injured", "injured", "uninjured"]
    view = game.human_view()
    assert [v["state"] for v in view["buildings"][0]["victims"]] == [
        "injured",
        "injured",
        "uninjured",
    ]
    # the robots go on with the fires: nobody carries an untreated victim
    assert not [e for e in game.game_log if e.data.get("task") == "carry"]
    game.step([Treat()])
    treated = run_until(game, lambda g, r: any(e.kind == "victim_treated" for e in r.game_events))
    assert treated.tick - events_of(game, "subtask_start", "H")[-1].tick == 80  # 8 s
    game.step([Treat()])
    run_until(game, lambda g, r: g.victim_state[2] == "treated")
    game.step([Treat()])
    assert rejections(game)[-1] == "There is no injured victim to treat in Building 1."
    run_until(game, lambda g, r: g.n_delivered == 2)
    carries = [e for e in events_of(game, "subtask_start") if e.data["task"] == "carry"]
    assert {e.data["victim"] for e in carries} == {1, 2}
    assert all(e.actor in ("R1", "R2") for e in carries)
    assert all(e.tick > treated.tick for e in carries)


def test_robots_never_treat_and_never_carry_untreated_victims(settings):
    game = game_a(settings)
    run_until(game, lambda g, r: False, max_ticks=10_000)
    assert game.outcome.reason == "time_limit" and game.outcome.time == 300.0
    assert all(game.searched[1:]) and not any(game.fire[1:])
    assert not events_of(game, "victim_treated") and game.n_delivered == 0
    assert not [e for e in game.game_log if e.data.get("task") in ("treat", "carry")]


def test_the_gas_rises_linearly_and_robots_shut_it_at_half_density(settings):
    game = game_a(settings)
    assert game.density(1000) == pytest.approx(1000 / 10 / 250)
    alarm = run_until(game, lambda g, r: any(e.kind == "gas_alarm" for e in r.game_events))
    assert alarm.tick == math.ceil(0.5 * 250 * 10)
    assert events_of(game, "gas_alarm")[0].data["reason"] == "density"
    run_until(game, lambda g, r: not g.leak_open)
    shut = events_of(game, "gas_shut")[0]
    assert shut.actor in ("R1", "R2") and shut.data["building"] == 4
    density = game.density()
    for _ in range(100):
        game.step()
    assert game.density() == density  # shutting stops the rise


def test_robots_go_for_the_gas_when_time_runs_short(settings):
    scenario = make_scenario(
        [(10, 30, False), (90, 90, False)], gas_building=2, explosion_time=40.0
    )
    game = game_a(settings, scenario=scenario)
    game.step()
    # need = 113 m / 7 m/s + 6 s shut ≈ 22 s; plus the 20 s margin exceeds the 40 s left
    assert events_of(game, "gas_alarm")[0].data["reason"] == "time"
    assigned = events_of(game, "gas_assigned")[0].actor
    assert {e.actor: e.data["task"] for e in events_of(game, "robot_plan")}[assigned] == "shut_gas"


def test_an_unattended_leak_explodes_at_its_time(settings):
    scenario = make_scenario(
        [(10, 30, False), (30, 10, False), (90, 90, False)], gas_building=3, explosion_time=30.0
    )
    game = game_a(settings, autonomy=0.0, scenario=scenario)  # always obeys

    def keep_them_busy(g):
        if g.tick % 10:
            return ()
        b = 1 + (g.tick // 10) % 2
        return [Instruct("R1", b), Instruct("R2", 3 - b)]

    result = run_until(game, lambda g, r: False, keep_them_busy)
    assert game.outcome.reason == "explosion" and not game.outcome.success
    assert result.tick == 300 and game.outcome.time == 30.0
    assert [e.kind for e in result.game_events][-2:] == ["explosion", "outcome"]


def _solo_policy(g):
    h = g.human
    if h.activity != "idle":
        return ()
    if h.location != 1:
        return [Move(1)]
    if not g.searched[1]:
        return [Search()]
    if any(g.victim_state[v] == "injured" for v in g.victims_at[1]):
        return [Treat()]
    if g.leak_open:
        return [ShutGas()]
    return ()


def test_success_when_searched_treated_delivered_and_shut(settings):
    scenario = make_scenario([(40, 40, False)], victims=[(1, True), (1, False)], gas_building=1)
    game = game_a(settings, scenario=scenario)
    result = run_until(game, lambda g, r: False, _solo_policy)
    assert game.outcome.success and game.outcome.reason == "completed"
    assert result.outcome is game.outcome
    assert (
        game.n_delivered == 1
        and not game.leak_open
        and game.human_view()["outcome"]["result"] == "success"
    )


def test_shutting_gas_elsewhere_is_refused(settings):
    game = game_a(settings)
    game.set_repair("R1", {"show_critical_states"})  # the human is shown where the gas is
    game.step([Move(1)])
    run_until(game, lambda g, r: g.human.location == 1)
    game.step([ShutGas()])
    assert rejections(game) == ["There is no gas leak in Building 1."]


def test_a_leak_the_human_has_not_learnt_of_cannot_be_shut_even_there(settings):
    # the same words wherever the human stands: the refusal does not tell where the gas is
    scenario = make_scenario([(10, 30, False), (90, 10, True), (90, 90, True)], gas_building=1)
    game = game_a(settings, scenario=scenario)
    game.step([Move(1)])
    run_until(game, lambda g, r: g.human.location == 1)
    assert game.human_view()["actions"]["shut_gas"] == {
        "ok": False,
        "reason": "You know of no gas leak in Building 1.",
    }
    game.step([ShutGas()])
    assert rejections(game) == ["You know of no gas leak in Building 1."]
    assert game.leak_open
    game.step([Search()])  # searching the gas building tells the human
    run_until(game, lambda g, r: g.searched[1])
    assert game.gas_known["source"] == "search"
    assert game.human_view()["actions"]["shut_gas"] == {"ok": True, "reason": None}
    result = game.step([ShutGas()])
    assert [r.applied for r in result.inputs] == [True]


def test_malformed_targets_are_rejected_not_raised(settings):
    game = game_a(settings)
    game.step([Move(9), Instruct("R1", 0), Inquire("R7"), Instruct("R3", 1)])
    assert rejections(game) == [
        "There is no building 9.",
        "There is no building 0.",
        "There is no robot R7.",
        "There is no robot R3.",
    ]
    assert not game.relational_log


def test_the_trial_is_over_after_the_outcome(settings):
    scenario = make_scenario([(40, 40, False)], victims=[(1, True)], gas_building=1)
    game = game_a(settings, scenario=scenario)
    run_until(game, lambda g, r: False, _solo_policy)
    tick = game.tick
    result = game.step([Move("shelter")])
    assert result.tick == tick and result.outcome is game.outcome
    assert result.game_events[0].data["reason"] == "The trial is over."
