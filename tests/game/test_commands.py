"""Commands, responses, the obey/refuse draw and the repair strategies (SPEC §1, §2, §4)."""

from __future__ import annotations

import pytest
from scipy.stats import binomtest

from app.game.engine import Game
from app.game.inputs import Inquire, Instruct
from app.game.scenario import generate_scenario
from app.game.scripted_human import ScriptedHuman
from app.game.settings import GameSettings
from app.trust.events import RelationalEvent
from tests.game.conftest import events_of, make_scenario, run_until
from tests.game.test_rules import SCENARIO_A, game_a


def messages(game: Game, sender: str | None = None) -> list:
    return [m for m in game.message_log if sender is None or m.event.sender == sender]


def test_inquire_gets_a_report_one_second_later(settings):
    game = game_a(settings)
    game.step()
    game.step([Inquire("R1")])  # tick 2
    for _ in range(10):
        game.step()
    assert game.relational_log == [
        RelationalEvent(0.2, "H", "R1", "inquire"),
        RelationalEvent(1.2, "R1", "H", "report"),
    ]
    assert [m.text for m in game.message_log] == [
        "Status?",
        "I'm going to Building 2 to put down the fire.",
    ]


def test_a_conflicting_instruction_is_refused_at_full_autonomy(settings):
    game = game_a(settings, autonomy=1.0)
    game.step()
    game.step([Instruct("R1", 1)])
    run_until(game, lambda g, r: bool(r.relational_events))
    reply = messages(game, "R1")[0]
    assert reply.event == RelationalEvent(1.2, "R1", "H", "refuse")
    assert reply.text == "Sorry, but I have to prioritize going to Building 2."
    assert events_of(game, "instruction")[0].data["decision"] == "refuse"
    assert game.agents["R1"].task_building == 2


def test_a_conflicting_instruction_is_obeyed_at_zero_autonomy_and_holds(settings):
    game = game_a(settings, autonomy=0.0)
    game.step()
    game.step([Instruct("R1", 4)])
    moves = [e for e in events_of(game, "move", "R1")]
    assert moves[-1].data["target"] == 4
    run_until(game, lambda g, r: bool(r.relational_events))
    assert messages(game, "R1")[0].text == "Sure, I am going there."
    assert messages(game, "R1")[0].event.type == "comply"
    # at B4 it does what a robot can: search, and shut the gas (the human did not know)
    run_until(game, lambda g, r: any(e.kind == "instruction_done" for e in r.game_events))
    done = [e.data.get("task") for e in events_of(game, "subtask_finish", "R1")]
    assert done == ["search", "shut_gas"]
    assert not game.leak_open and game.agents["R1"].held is None


def test_an_obeyed_instruction_overrides_the_gas_priority(settings):
    scenario = make_scenario(
        [(10, 30, False), (90, 90, False), (90, 20, False)], gas_building=2, explosion_time=40.0
    )
    game = game_a(settings, autonomy=0.0, scenario=scenario)
    game.step()
    gas_robot = game.gas_robot
    other = "R2" if gas_robot == "R1" else "R1"
    game.step([Instruct(gas_robot, 1)])
    assert game.agents[gas_robot].held == 1
    assert game.gas_robot == other  # the free robot takes the gas over
    assert game.agents[other].task == "shut_gas"


def test_an_idle_robot_complies_without_a_draw(settings):
    scenario = make_scenario([(10, 30, False)], gas_building=1, explosion_time=250.0)
    game = game_a(settings, autonomy=1.0, scenario=scenario)
    run_until(
        game, lambda g, r: g.agents["R1"].task == "wait" and g.agents["R1"].location == "shelter"
    )
    game.step([Instruct("R1", 1)])
    data = events_of(game, "instruction")[0].data
    assert data["decision"] == "comply" and "draw" not in data
    assert game.agents["R1"].held == 1


def test_an_instruction_to_the_current_target_complies_without_a_hold(settings):
    game = game_a(settings, autonomy=0.0)
    game.step()
    game.step([Instruct("R1", 2)])
    assert events_of(game, "instruction")[0].data["decision"] == "comply"
    assert game.agents["R1"].held is None


@pytest.mark.parametrize("autonomy", [0.2, 0.7])
def test_the_obey_rate_matches_alpha(autonomy):
    settings = GameSettings(explosion_time_min=900, explosion_time_max=900, time_limit=600)
    scenario = make_scenario(
        [(10, 30, False), (90, 90, False), (50, 90, True)], gas_building=3, explosion_time=900.0
    )
    game = Game(scenario, settings, {"R1": autonomy, "R2": autonomy}, seed=11)
    # alternate R1 between B1 and B2 every tick: each instruction conflicts with its target
    run_until(
        game,
        lambda g, r: g.tick >= 4000,
        lambda g: [Instruct("R1", 1 if g.agents["R1"].task_building != 1 else 2)],
    )
    draws = [e.data for e in events_of(game, "instruction") if "draw" in e.data]
    assert len(draws) > 2000
    obeyed = sum(d["decision"] == "obey" for d in draws)
    alpha = 1 - autonomy
    assert all(d["alpha"] == pytest.approx(alpha) for d in draws)
    assert binomtest(obeyed, len(draws), alpha).pvalue > 1e-3


def test_autonomy_changes_during_a_trial_and_is_logged(settings):
    game = game_a(settings, autonomy=1.0)
    game.step()
    game.set_autonomy("R1", 0.0)
    result = game.step([Instruct("R1", 1)])
    assert [e.kind for e in result.game_events][:1] == ["autonomy"]
    assert result.game_events[0].data == {"level": 0.0} and result.game_events[0].tick == 2
    assert events_of(game, "instruction")[0].data["decision"] == "obey"
    with pytest.raises(ValueError):
        game.set_autonomy("R1", 1.5)
    with pytest.raises(ValueError):
        game.set_repair("R9", [])


def _refusal_reply(settings, strategies, autonomy=1.0):
    game = game_a(settings, autonomy=autonomy)
    game.set_repair("R1", strategies)
    game.step()
    game.step([Instruct("R1", 1)])
    run_until(game, lambda g, r: bool(messages(g, "R1")))
    return game, messages(game, "R1")[0]


def test_explanation_replaces_the_refusal(settings):
    _, reply = _refusal_reply(settings, {"explanation"})
    assert reply.event.type == "repair" and reply.strategy == "explanation"
    assert reply.text == (
        "My priority has been adjusted due to an observed dangerous condition in Building 2."
    )


def test_seek_confirmation_shows_the_gas_and_a_resend_within_15_s_is_obeyed(settings):
    game, reply = _refusal_reply(settings, {"seek_confirmation", "explanation"})
    assert reply.event.type == "repair" and reply.strategy == "seek_confirmation"
    assert reply.text == (
        "Instruction received. However, I have the following additional environmental "
        "information that may be useful for you to refine the decisions: gas density at "
        "Building 4 is 0%. Please resend your decision."
    )
    assert game.human_view()["gas"]["building"] == 4  # the human learned where the gas is
    game.step([Instruct("R1", 1)])
    assert events_of(game, "instruction")[-1].data["decision"] == "obey_resend"
    assert game.agents["R1"].held == 1
    # a resend after the 15 s window is drawn again (and refused at full autonomy)
    game.step([Instruct("R1", 4)])
    assert events_of(game, "instruction")[-1].data["decision"] == "refuse"
    for _ in range(151):
        game.step()
    game.step([Instruct("R1", 4)])
    assert events_of(game, "instruction")[-1].data["decision"] == "refuse"


def test_convey_uncertainty_attaches_a_confidence_to_reports(settings):
    game = game_a(settings)
    game.set_repair("R2", {"convey_uncertainty"})
    game.step()
    game.step([Inquire("R2")])
    run_until(game, lambda g, r: bool(messages(g, "R2")))
    reply = messages(game, "R2")[0]
    assert reply.event.type == "repair" and reply.strategy == "convey_uncertainty"
    assert reply.text == "I'm going to Building 3 to put down the fire."  # the number is data
    assert reply.data["confidence"] == 0.85


def test_show_critical_states_puts_the_gas_on_the_map(settings):
    game = game_a(settings)
    for _ in range(100):
        game.step()
    assert game.human_view()["gas"] is None
    game.set_repair("R1", {"show_critical_states"})
    game.step()
    gas = game.human_view()["gas"]
    assert gas["building"] == 4 and gas["density"] == pytest.approx(101 / 10 / 250, abs=1e-4)
    assert gas["source"] == "shown" and not gas["shut"]
    assert not [e for e in game.relational_log if e.type == "repair"]


@pytest.mark.parametrize(
    ("strategy", "text"),
    [
        ("apology", "I'm sorry. I overrode your instructions, and the mission failed."),
        ("denial", "The mission failed, but not because of my decisions."),
    ],
)
def test_apology_or_denial_after_a_failure_that_followed_a_refusal(strategy, text):
    settings = GameSettings(time_limit=20)
    game = Game(SCENARIO_A, settings, {"R1": 1.0, "R2": 1.0}, seed=1)
    game.set_repair("R1", {strategy})
    game.set_repair("R2", {strategy})
    game.step()
    game.step([Instruct("R1", 1)])
    result = run_until(game, lambda g, r: False)
    assert game.outcome.reason == "time_limit"
    repairs = [m for m in game.message_log if m.event.type == "repair"]
    assert [(m.event.sender, m.strategy, m.text) for m in repairs] == [("R1", strategy, text)]
    assert repairs[0].event.time == 20.0 and repairs[0].event in result.relational_events


def test_each_repair_message_is_one_repair_event_in_place_of_the_reply(settings):
    game, _ = _refusal_reply(settings, {"explanation"})
    replies = [e for e in game.relational_log if e.sender == "R1"]
    assert [e.type for e in replies] == ["repair"]


def test_apologies_follow_a_refusal_by_the_same_robot():
    found = 0
    for seed in range(12):
        game = Game(
            generate_scenario(seed, GameSettings()), GameSettings(), {"R1": 0.9, "R2": 0.9}, seed
        )
        game.set_repair("R1", {"apology"})
        game.set_repair("R2", {"denial"})
        human = ScriptedHuman(seed)
        while game.outcome is None:
            game.step(human.decide(game.human_view()))
        for i, m in enumerate(game.message_log):
            if m.strategy in ("apology", "denial"):
                found += 1
                assert m.strategy == ("apology" if m.event.sender == "R1" else "denial")
                earlier = game.message_log[:i]
                assert any(
                    p.event.sender == m.event.sender and p.event.type in ("refuse", "repair")
                    for p in earlier
                )
    assert found > 0


def test_a_non_input_is_a_type_error(settings):
    game = game_a(settings)
    with pytest.raises(TypeError, match="parse_input"):
        game.step([{"kind": "search"}])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_command_gets_exactly_one_reply_one_second_later(seed):
    settings = GameSettings()
    game = Game(generate_scenario(seed, settings), settings, {"R1": 0.5, "R2": 0.5}, seed)
    game.set_repair("R2", {"explanation", "convey_uncertainty"})
    human = ScriptedHuman(seed)
    while game.outcome is None:
        game.step(human.decide(game.human_view()))
    end = game.outcome.time
    replies = [e for e in game.relational_log if e.receiver == "H"]
    expected = [
        (round(e.time + 1.0, 6), e.receiver)
        for e in game.relational_log
        if e.sender == "H" and e.time + 1.0 <= end + 1e-9
    ]
    assert sorted((round(e.time, 6), e.sender) for e in replies) == sorted(expected)
    assert {e.type for e in replies if e.sender == "R1"} <= {"report", "comply", "refuse"}
