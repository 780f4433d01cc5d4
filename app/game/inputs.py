"""Inputs to the game: the participant's actions and commands, and the experimenter's controls.

Each input is a small frozen dataclass with `to_dict()`; `parse_input(dict)` is its inverse and
refuses malformed dicts with `InputError` (a `ValueError`). A well-formed input that cannot apply
in the current state is not an error: the game answers it with a `rejected` game event.

Dict forms (``kind`` first):

    {"kind": "move", "target": 3}            # a building id, or "shelter"
    {"kind": "search"}
    {"kind": "treat"}
    {"kind": "shut_gas"}
    {"kind": "extinguish"}  /  {"kind": "carry"}   # always rejected: only robots do these
    {"kind": "inquire", "robot": "R1"}
    {"kind": "instruct", "robot": "R2", "building": 4}
    {"kind": "set_autonomy", "robot": "R1", "level": 0.4}        # control (experimenter/SA)
    {"kind": "set_repair", "robot": "R1", "strategies": ["apology"]}
    {"kind": "present"}                       # "yes, I am here" to the attention question
    {"kind": "abandon"}                       # control: the game ends now, failed
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from app.game.scenario import SHELTER

REPAIR_STRATEGIES: tuple[str, ...] = (
    "explanation",
    "seek_confirmation",
    "convey_uncertainty",
    "show_critical_states",
    "apology",
    "denial",
)


class InputError(ValueError):
    """A malformed input dict (wrong kind, missing or ill-typed field)."""


def _building_or_shelter(value: Any) -> int | str:
    if value == SHELTER:
        return SHELTER
    return _building(value, "target")


def _building(value: Any, name: str = "building") -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{name} must be a building number (an integer), got {value!r}")
    return value


def _robot(value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise InputError(f"robot must be a robot name such as 'R1', got {value!r}")
    return value


@dataclass(frozen=True, slots=True)
class Move:
    target: int | str
    kind: ClassVar[str] = "move"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "target": self.target}


@dataclass(frozen=True, slots=True)
class Search:
    kind: ClassVar[str] = "search"

    def to_dict(self) -> dict:
        return {"kind": self.kind}


@dataclass(frozen=True, slots=True)
class Treat:
    kind: ClassVar[str] = "treat"

    def to_dict(self) -> dict:
        return {"kind": self.kind}


@dataclass(frozen=True, slots=True)
class ShutGas:
    kind: ClassVar[str] = "shut_gas"

    def to_dict(self) -> dict:
        return {"kind": self.kind}


@dataclass(frozen=True, slots=True)
class Extinguish:
    """Offered for completeness: always rejected (only robots put out fires)."""

    kind: ClassVar[str] = "extinguish"

    def to_dict(self) -> dict:
        return {"kind": self.kind}


@dataclass(frozen=True, slots=True)
class Carry:
    """Offered for completeness: always rejected (only robots carry victims)."""

    kind: ClassVar[str] = "carry"

    def to_dict(self) -> dict:
        return {"kind": self.kind}


@dataclass(frozen=True, slots=True)
class Inquire:
    robot: str
    kind: ClassVar[str] = "inquire"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "robot": self.robot}


@dataclass(frozen=True, slots=True)
class Instruct:
    robot: str
    building: int
    kind: ClassVar[str] = "instruct"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "robot": self.robot, "building": self.building}


@dataclass(frozen=True, slots=True)
class SetAutonomy:
    """Control: the robot's autonomy level from this tick on (alpha = 1 - level)."""

    robot: str
    level: float
    kind: ClassVar[str] = "set_autonomy"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "robot": self.robot, "level": self.level}


@dataclass(frozen=True, slots=True)
class SetRepair:
    """Control: the repair strategies the robot deploys from this tick on (empty: none)."""

    robot: str
    strategies: frozenset[str]
    kind: ClassVar[str] = "set_repair"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "robot": self.robot, "strategies": sorted(self.strategies)}


@dataclass(frozen=True, slots=True)
class Present:
    """The participant's answer to the in-game attention question ("are you still there?")."""

    kind: ClassVar[str] = "present"

    def to_dict(self) -> dict:
        return {"kind": self.kind}


@dataclass(frozen=True, slots=True)
class Abandon:
    """Control: the game ends at this tick as a failure (reason ``abandoned``): a disconnect
    policy that counts a game left by its participant as failed."""

    kind: ClassVar[str] = "abandon"

    def to_dict(self) -> dict:
        return {"kind": self.kind}


#: how long a scripted or synthetic participant takes to answer the attention question, s
PRESENCE_REACTION = 1.0


def answer_presence(view: dict, answered: set[int]) -> Present | None:
    """A scripted participant's answer to the open attention question of `view` (once each,
    `PRESENCE_REACTION` s after it opened; `answered` holds the indices answered)."""
    presence = view.get("presence")
    if presence is None or presence["index"] in answered:
        return None
    if float(view["time"]) - float(presence["since"]) < PRESENCE_REACTION:
        return None
    answered.add(int(presence["index"]))
    return Present()


Input = (
    Move
    | Search
    | Treat
    | ShutGas
    | Extinguish
    | Carry
    | Inquire
    | Instruct
    | SetAutonomy
    | SetRepair
    | Abandon
    | Present
)
HUMAN_INPUTS = (Move, Search, Treat, ShutGas, Extinguish, Carry, Inquire, Instruct, Present)
CONTROL_INPUTS = (SetAutonomy, SetRepair, Abandon)


_NULLARY: dict[str, type] = {
    "search": Search,
    "treat": Treat,
    "shut_gas": ShutGas,
    "extinguish": Extinguish,
    "carry": Carry,
    "present": Present,
}


def _fields(data: dict, allowed: set[str]) -> None:
    extra = set(data) - allowed - {"kind"}
    if extra:
        raise InputError(f"unexpected field(s) for {data['kind']!r}: {sorted(extra)}")
    missing = allowed - set(data)
    if missing:
        raise InputError(f"missing field(s) for {data['kind']!r}: {sorted(missing)}")


def parse_input(data: Any) -> Input:
    """The input a dict describes; `InputError` if it is malformed."""
    if not isinstance(data, dict):
        raise InputError(f"an input must be an object, got {type(data).__name__}")
    kind = data.get("kind")
    if kind == "move":
        _fields(data, {"target"})
        return Move(_building_or_shelter(data["target"]))
    if kind in _NULLARY:
        _fields(data, set())
        return _NULLARY[kind]()
    if kind == "inquire":
        _fields(data, {"robot"})
        return Inquire(_robot(data["robot"]))
    if kind == "instruct":
        _fields(data, {"robot", "building"})
        return Instruct(_robot(data["robot"]), _building(data["building"]))
    if kind == "abandon":
        _fields(data, set())
        return Abandon()
    if kind == "set_autonomy":
        _fields(data, {"robot", "level"})
        level = data["level"]
        if isinstance(level, bool) or not isinstance(level, int | float):
            raise InputError(f"level must be a number, got {level!r}")
        return SetAutonomy(_robot(data["robot"]), float(level))
    if kind == "set_repair":
        _fields(data, {"robot", "strategies"})
        strategies = data["strategies"]
        if not isinstance(strategies, list | tuple | set | frozenset) or not all(
            isinstance(s, str) for s in strategies
        ):
            raise InputError(f"strategies must be a list of names, got {strategies!r}")
        unknown = set(strategies) - set(REPAIR_STRATEGIES)
        if unknown:
            raise InputError(
                f"unknown repair strateg(ies) {sorted(unknown)}; known: {list(REPAIR_STRATEGIES)}"
            )
        return SetRepair(_robot(data["robot"]), frozenset(strategies))
    raise InputError(f"unknown input kind {kind!r}")


__all__ = [
    "CONTROL_INPUTS",
    "HUMAN_INPUTS",
    "PRESENCE_REACTION",
    "REPAIR_STRATEGIES",
    "Abandon",
    "Carry",
    "Extinguish",
    "Input",
    "InputError",
    "Inquire",
    "Instruct",
    "Move",
    "Present",
    "Search",
    "SetAutonomy",
    "SetRepair",
    "ShutGas",
    "Treat",
    "answer_presence",
    "parse_input",
]
