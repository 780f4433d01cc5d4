import json

from app.game import DEFAULT_SETTINGS, Game, generate_scenario
from app.game.headless import play_trial


def test_a_trial_runs_to_an_outcome_and_views_are_json():
    game, _ = play_trial(1, {"R1": 0.9, "R2": 0.1})
    assert game.outcome is not None
    json.dumps(game.human_view())
    json.dumps(game.full_state())


def test_robots_alone_search_everything_but_cannot_treat():
    game = Game(generate_scenario(1, DEFAULT_SETTINGS), DEFAULT_SETTINGS, {"R1": 0.5, "R2": 0.5})
    while game.outcome is None:
        game.step()
    assert game.outcome.reason == "time_limit"
    assert all(game.searched[1:])
