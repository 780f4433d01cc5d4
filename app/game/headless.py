"""Headless play: one trial of the engine with the scripted human, tick by tick."""

from __future__ import annotations

from collections.abc import Mapping

from app.game.engine import Game
from app.game.scenario import generate_scenario
from app.game.scripted_human import ScriptedHuman
from app.game.settings import DEFAULT_SETTINGS, GameSettings


def play_trial(
    seed: int,
    autonomy: Mapping[str, float],
    *,
    settings: GameSettings = DEFAULT_SETTINGS,
    human: ScriptedHuman | None = None,
) -> tuple[Game, ScriptedHuman]:
    """Play scenario `seed` to its outcome; the human decides on every tick's view.

    The game's seed (obey/refuse draws) and the scripted human's seed are `seed` too unless a
    human is given. Returns the finished game (its logs hold every event) and the human.
    """
    game = Game(generate_scenario(seed, settings), settings, autonomy, seed)
    human = human if human is not None else ScriptedHuman(seed)
    while game.outcome is None:
        game.step(human.decide(game.human_view()))
    return game, human


__all__ = ["play_trial"]
