from __future__ import annotations

import copy
from typing import Any

import pytest

from app.game.engine import Game
from app.game.scenario import generate_scenario
from app.game.settings import DEFAULT_SETTINGS
from app.participants import SyntheticParticipant, TrialPlayer


def play(
    seed: int, autonomy: float, participant: SyntheticParticipant | None = None, **kw: Any
) -> tuple[Game, TrialPlayer, list[dict[str, Any]]]:
    """One trial to its outcome; returns the game, the player and every view it decided on."""
    settings = kw.pop("settings", DEFAULT_SETTINGS)
    view_of = kw.pop("view_of", lambda game: game.human_view())
    sp = participant or SyntheticParticipant(seed, **kw)
    player = sp.start_trial("c")
    game = Game(generate_scenario(seed, settings), settings, {"R1": autonomy, "R2": autonomy}, seed)
    views = []
    while True:
        view = view_of(game)
        views.append(copy.deepcopy(view) if len(views) < 1 else view)
        inputs = player.decide(view)
        if game.outcome is not None:
            break
        game.step(inputs)
    sp.end_trial(player)
    return game, player, views


@pytest.fixture
def base_view() -> dict[str, Any]:
    settings = DEFAULT_SETTINGS
    game = Game(generate_scenario(7, settings), settings, {"R1": 0.5, "R2": 0.5}, 7)
    return copy.deepcopy(game.human_view())


def message(time: float, sender: str, kind: str, strategy: str | None = None) -> dict[str, Any]:
    receiver = "H" if sender != "H" else "R1"
    return {
        "time": time,
        "sender": sender,
        "receiver": receiver,
        "type": kind,
        "weight": 1.0,
        "text": "",
        "strategy": strategy,
        "data": {},
    }
