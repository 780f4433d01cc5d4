"""The vocabulary of the export's description: column and table types, the value sets, and the
columns many files share (`app.data.export.columns` describes the files with them)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, get_args

from app.autonomy.strategies import Period
from app.constants import ROBOTS
from app.data.models import AutonomySource, InputSource, TrialStatus
from app.data.study_models import (
    STORED_OUTCOMES,
    TRIAL_PHASES,
    ParticipantStatus,
)
from app.game.inputs import CONTROL_KINDS, PARTICIPANT_KINDS
from app.trust.dynamics import PARAMETER_NAMES
from app.trust.dynamics import PARAMETER_SOURCES as DYNAMICS_PARAMETER_SOURCES
from app.trust.events import EVENT_TYPES as TRUST_EVENT_TYPES
from app.trust.events import HUMAN
from app.trust.grounding import GROUNDING_SOURCES as TRUST_GROUNDING_SOURCES
from app.trust.registry import DYNAMICS, PAPER
from app.trust.statistics import STATISTIC_NAMES

TYPES = ("string", "integer", "number", "boolean", "datetime")

# the value sets, each taken from where the values are defined
PHASES = TRIAL_PHASES
TRIAL_STATUSES = tuple(s.value for s in TrialStatus)
PARTICIPANT_STATUSES = tuple(s.value for s in ParticipantStatus)
#: the outcomes a participant's record can hold (screened_out and study_full are visitors')
PARTICIPANT_OUTCOMES = STORED_OUTCOMES
EVENT_TYPES = TRUST_EVENT_TYPES
ACTORS = (HUMAN, *ROBOTS)
PERIODS: tuple[str, ...] = get_args(Period)
GROUNDING_SOURCES = TRUST_GROUNDING_SOURCES
STATISTICS = STATISTIC_NAMES
#: a fits.csv row's parameter: the paper's six statistics, and for a trust-dynamics grounding
#: every parameter of that model (its names start with the six)
FIT_PARAMETERS = PARAMETER_NAMES
PARAMETER_SOURCES = DYNAMICS_PARAMETER_SOURCES
TRUST_MODELS = (PAPER, DYNAMICS)
INPUT_SOURCES = tuple(s.value for s in InputSource)
AUTONOMY_SOURCES = tuple(s.value for s in AutonomySource)
INPUT_KINDS = tuple(sorted(PARTICIPANT_KINDS | CONTROL_KINDS))
#: who excluded a participant (app.data.export.reasons): on the console, or the attention rule
EXCLUDED_BY = ("experimenter", "attention_rule")
#: where a reported trust comes from: the survey after practice, the probe after a main game
TRUST_REPORT_SOURCES = ("survey", "probe")
POSTERIOR_GRID = tuple(round(0.1 * i, 1) for i in range(11))


@dataclass(frozen=True, slots=True)
class Column:
    name: str
    type: str
    description: str
    unit: str | None = None
    enum: tuple[str, ...] | None = None
    required: bool = False
    minimum: float | None = None
    maximum: float | None = None

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f"column {self.name}: unknown type {self.type!r}")


@dataclass(frozen=True, slots=True)
class ForeignKey:
    fields: tuple[str, ...]
    table: str
    reference: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class Table:
    name: str  # the file is NAME.csv
    row: str  # "one row per ..."
    description: str
    columns: tuple[Column, ...]
    primary_key: tuple[str, ...] = ()
    foreign_keys: tuple[ForeignKey, ...] = ()
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def file(self) -> str:
        return f"{self.name}.csv"

    @property
    def header(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns)

    def column(self, name: str) -> Column:
        for c in self.columns:
            if c.name == name:
                return c
        raise KeyError(name)


def string(name: str, description: str, **kw: Any) -> Column:
    return Column(name, "string", description, **kw)


def integer(name: str, description: str, **kw: Any) -> Column:
    return Column(name, "integer", description, **kw)


def number(name: str, description: str, **kw: Any) -> Column:
    return Column(name, "number", description, **kw)


def boolean(name: str, description: str, **kw: Any) -> Column:
    return Column(name, "boolean", description, **kw)


def moment(name: str, description: str, **kw: Any) -> Column:
    return Column(name, "datetime", description, **kw)


def to_participant() -> ForeignKey:
    return ForeignKey(("participant",), "participants", ("participant",))


def to_trial() -> ForeignKey:
    return ForeignKey(("trial",), "trials", ("trial",))


PARTICIPANT = string(
    "participant", "the participant's pseudonymous code (opaque, random)", required=True
)
TRIAL = integer("trial", "the game's id (the key of trials.csv)", required=True)
TICK = integer("tick", "game tick (10 Hz) it happened at; 0 is the trial start", minimum=0)
POSITION_IN_TICK = integer(
    "position", "order within the tick (log order = tick, position)", minimum=0
)
GAME_TIME = number("time", "game time since the trial start", unit="s", minimum=0)
#: the columns that place a row in a trial's log, in this order (inputs, game events)
LOGGED = (TRIAL, TICK, POSITION_IN_TICK, GAME_TIME)
LOG_KEY = ("trial", "tick", "position")
ROBOT = string("robot", "the robot", enum=ROBOTS, required=True)
WINDOW = integer("window", "1-based window number within the game", required=True, minimum=1)
WINDOW_START = number("t_start", "window start", unit="s", minimum=0)
#: a trust-filter window of one robot in one game (windows, latent trust)
WINDOW_KEY = ("trial", "robot", "window")
