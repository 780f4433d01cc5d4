"""Fixtures for the game tests: hand-made scenarios and small drivers."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import pytest

from app.game.engine import Game
from app.game.inputs import Input
from app.game.scenario import Building, Scenario, Victim
from app.game.settings import GameSettings
from app.game.types import StepResult


def make_scenario(
    buildings: Sequence[tuple[float, float, bool]],
    victims: Sequence[tuple[int, bool]] = (),
    gas_building: int = 1,
    explosion_time: float = 200.0,
    shelter: tuple[float, float] = (10.0, 10.0),
) -> Scenario:
    """buildings: (x, y, fire) numbered from 1; victims: (building, injured) numbered from 1."""
    vs = tuple(Victim(i + 1, b, injured) for i, (b, injured) in enumerate(victims))
    bs = tuple(
        Building(i + 1, x, y, fire, tuple(v.id for v in vs if v.building == i + 1))
        for i, (x, y, fire) in enumerate(buildings)
    )
    return Scenario(0, shelter, bs, vs, gas_building, explosion_time)


@pytest.fixture
def settings() -> GameSettings:
    return GameSettings()


def run_until(
    game: Game,
    done: Callable[[Game, StepResult], bool],
    inputs: Callable[[Game], Sequence[Input]] = lambda g: (),
    max_ticks: int = 5000,
) -> StepResult:
    for _ in range(max_ticks):
        result = game.step(inputs(game))
        if done(game, result) or game.outcome is not None:
            return result
    raise AssertionError("condition not reached")


def events_of(game: Game, kind: str, actor: str | None = None) -> list:
    return [e for e in game.game_log if e.kind == kind and (actor is None or e.actor == actor)]
