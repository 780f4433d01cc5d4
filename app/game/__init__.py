"""The SAR game (SPEC §1–§2): settings, scenario generation, the engine, the scripted human.

Pure and seeded: no wall clock, no I/O, no global random state.
"""

from app.game.engine import Game, GameEvent, Message, Outcome, StepResult, replay
from app.game.inputs import parse_input
from app.game.scenario import Scenario, generate_scenario
from app.game.settings import DEFAULT_SETTINGS, GameSettings

__all__ = [
    "DEFAULT_SETTINGS",
    "Game",
    "GameEvent",
    "GameSettings",
    "Message",
    "Outcome",
    "Scenario",
    "StepResult",
    "generate_scenario",
    "parse_input",
    "replay",
]
