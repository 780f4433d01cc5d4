"""The SAR game (SPEC §1–§2): settings, scenario generation, the engine, the scripted human.

Pure and seeded: no wall clock, no I/O, no global random state.
"""

from app.game.engine import Game, replay
from app.game.headless import play_trial
from app.game.inputs import parse_input
from app.game.scenario import Scenario, generate_scenario
from app.game.scripted_human import DEFAULT_THETA, ReactiveTrust, ScriptedHuman
from app.game.settings import DEFAULT_SETTINGS, GameSettings
from app.game.texts import DEFAULT_WORDING, Wording
from app.game.types import GameEvent, InputResult, Message, Outcome, StepResult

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
