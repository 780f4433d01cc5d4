"""The SAR game (SPEC §1–§2): settings, scenario generation, the engine, the scripted human.

Pure and seeded: no wall clock, no I/O, no global random state.

Names are imported lazily, so that importing one module of the package (``app.game.inputs``,
``app.game.settings``; a protocol file's checks need them) does not load the engine.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from app.game.engine import Game, replay
    from app.game.headless import play_trial
    from app.game.inputs import parse_input
    from app.game.scenario import Scenario, generate_scenario
    from app.game.scripted_human import DEFAULT_THETA, ReactiveTrust, ScriptedHuman
    from app.game.settings import DEFAULT_SETTINGS, GameSettings
    from app.game.texts import DEFAULT_WORDING, Wording
    from app.game.types import GameEvent, InputResult, Message, Outcome, StepResult

_EXPORTS = {
    "Game": "app.game.engine",
    "replay": "app.game.engine",
    "play_trial": "app.game.headless",
    "parse_input": "app.game.inputs",
    "Scenario": "app.game.scenario",
    "generate_scenario": "app.game.scenario",
    "DEFAULT_THETA": "app.game.scripted_human",
    "ReactiveTrust": "app.game.scripted_human",
    "ScriptedHuman": "app.game.scripted_human",
    "DEFAULT_SETTINGS": "app.game.settings",
    "GameSettings": "app.game.settings",
    "DEFAULT_WORDING": "app.game.texts",
    "Wording": "app.game.texts",
    "GameEvent": "app.game.types",
    "InputResult": "app.game.types",
    "Message": "app.game.types",
    "Outcome": "app.game.types",
    "StepResult": "app.game.types",
}

__all__ = [
    "DEFAULT_SETTINGS",
    "DEFAULT_THETA",
    "DEFAULT_WORDING",
    "Game",
    "GameEvent",
    "GameSettings",
    "InputResult",
    "Message",
    "Outcome",
    "ReactiveTrust",
    "Scenario",
    "ScriptedHuman",
    "StepResult",
    "Wording",
    "generate_scenario",
    "parse_input",
    "play_trial",
    "replay",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'app.game' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
