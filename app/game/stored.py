"""A stored trial's game again: its game at tick 0 from its columns, and its logged inputs as
they were applied, for a replay (the game is pure and seeded: the same inputs give the same
game, event for event).

The live room (app.live.trials.factory), the console's replay (app.console.replay), the
export's idle exposures (app.data.export) and the practice grounding (app.study.practice) all
rebuild a trial's game this way.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping
from typing import Any

from app.game.engine import Game
from app.game.inputs import NOT_APPLIED, Input, restore_input
from app.game.scenario import generate_scenario
from app.game.settings import GameSettings


def build_game(fields: Mapping[str, Any]) -> Game:
    """A trial's game at tick 0 from its columns (seed, settings, autonomy, repair): what its
    room starts from, and what a replay of its logged inputs starts from."""
    gs = GameSettings.model_validate(fields["settings"])
    seed = int(fields["seed"])
    game = Game(generate_scenario(seed, gs), gs, dict(fields["autonomy"]), seed)
    for robot, strategies in (fields.get("repair") or {}).items():
        if strategies:
            game.set_repair(robot, strategies)
    return game


def applied_inputs(rows: Iterable[tuple[int, str | None, Any]]) -> dict[int, list[Input]]:
    """The logged inputs ``(tick, reason, payload)``, in log order, that a replay applies, by
    tick (the controls included; the inputs not applied left out)."""
    out: dict[int, list[Input]] = defaultdict(list)
    for tick, reason, payload in rows:
        if not (reason or "").startswith(NOT_APPLIED):
            out[int(tick)].append(restore_input(payload))
    return dict(out)


__all__ = ["NOT_APPLIED", "applied_inputs", "build_game"]
