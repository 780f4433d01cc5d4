"""The robots' sentences are data: a protocol sets them, bad templates are refused clearly."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from app.game.engine import Game
from app.game.inputs import Inquire, Instruct
from app.game.settings import GameSettings
from app.game.texts import DEFAULT_WORDING, Wording
from app.study.protocol import ProtocolError, parse_protocol
from tests.game.conftest import events_of, make_scenario, run_until

# B1 quiet and near; B2, B3 far and burning (the robots' first targets); B4 holds the gas
SCENARIO = make_scenario(
    buildings=[(10, 30, False), (90, 10, True), (90, 90, True), (50, 90, False)],
    victims=[(1, True)],
    gas_building=4,
    explosion_time=250.0,
)


def robot_messages(game: Game, robot: str) -> list:
    return [m for m in game.message_log if m.event.sender == robot]


def test_a_game_says_what_its_settings_word():
    wording = Wording(
        refuse="No. {place} first.",
        report_to_extinguish="Fire at {building}, on my way.",
        instruct="Please go to B{building}.",
    )
    game = Game(SCENARIO, GameSettings(wording=wording), {"R1": 1.0, "R2": 1.0}, seed=7)
    game.step()
    game.step([Instruct("R1", 1), Inquire("R2")])
    run_until(game, lambda g, r: len(robot_messages(g, "R1")) and len(robot_messages(g, "R2")))
    assert [m.text for m in game.message_log if m.event.sender == "H"] == [
        "Please go to B1.",
        "Status?",
    ]
    target = events_of(game, "instruction", "R1")[0].data["robot_target"]
    assert robot_messages(game, "R1")[0].text == f"No. Building {target} first."
    assert robot_messages(game, "R2")[0].text == "Fire at 3, on my way."
    assert game.human_view()["commands"] == {
        "inquire": "Status?",
        "instruct": "Please go to B{building}.",
    }


def test_the_default_wording_is_the_specs():
    assert DEFAULT_WORDING.say("comply") == "Sure, I am going there."
    assert DEFAULT_WORDING.say("refuse", place="Building 4") == (
        "Sorry, but I have to prioritize going to Building 4."
    )
    assert DEFAULT_WORDING.say("seek_confirmation", building=4, density=62).endswith(
        "gas density at Building 4 is 62%. Please resend your decision."
    )


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"comply": "Going to {building}."}, "comply uses {building}; its fields: none"),
        ({"refuse": "Not {where}."}, "refuse uses {where}; its fields: {place}"),
        ({"refuse": "Not {place!r}."}, "only plain named fields"),
        ({"report_to_search": "Searching {0}."}, "only plain named fields"),
        ({"greeting": "Hello."}, "greeting"),
    ],
)
def test_a_template_with_an_unknown_field_is_refused(changes, message):
    with pytest.raises(ValidationError, match=message.replace("{", r"\{").replace("}", r"\}")):
        Wording(**changes)


def test_a_protocol_sets_the_wording_and_names_a_bad_one():
    protocol = parse_protocol(
        'game:\n  wording:\n    comply: "On my way."\n    apology_failure: "Sorry."\n'
    )
    assert protocol.game.wording.comply == "On my way."
    assert protocol.game.wording.refuse == DEFAULT_WORDING.refuse
    with pytest.raises(ProtocolError, match="wording"):
        parse_protocol('game:\n  wording:\n    comply: "To {building}."\n')


def test_every_building_a_message_names_is_in_its_data():
    """The page points at a message's building from its data: never from the text."""
    import re

    from app.game.headless import play_trial
    from app.game.scripted_human import ScriptedHuman
    from app.game.settings import DEFAULT_SETTINGS

    named = 0
    for seed in (1, 4):
        game, _ = play_trial(seed, {"R1": 0.9, "R2": 0.9}, human=ScriptedHuman(seed, trust=0.1))
        game2 = Game(game.scenario, DEFAULT_SETTINGS, {"R1": 0.9, "R2": 0.9}, seed)
        game2.set_repair("R1", {"convey_uncertainty", "explanation", "apology"})
        game2.set_repair("R2", {"seek_confirmation", "denial"})
        human = ScriptedHuman(seed, trust=0.1)
        while game2.outcome is None:
            game2.step(human.decide(game2.human_view()))
        for m in game.message_log + game2.message_log:
            found = re.findall(r"Building (\d+)", m.text)
            if found:
                named += 1
                about = m.data.get("building", m.data.get("gas_building"))
                assert about == int(found[0]), m
    assert named > 50
