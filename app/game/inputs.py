"""Inputs to the game: the participant's actions and commands, and the experimenter's controls.

This module is the one schema of an input. Each input is a small frozen dataclass whose field
types carry their constraints (a building number from 0 to `MAX_BUILDING_ID`, a robot name, a
known repair strategy); `parse_input(dict)` validates a dict against them (Pydantic, strict: a
JSON ``true`` or ``2.0`` is no building number) and refuses a malformed one with `InputError`
(a `ValueError`) whose message says what is wrong. `to_dict()` is its inverse. The live server's
websocket takes a participant's input through `parse_participant_input` and nothing else. A
well-formed input that cannot apply in the current state is not an error: the game answers it
with a `rejected` game event.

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

from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from typing import Annotated, Any, ClassVar, Literal, cast, get_args

from pydantic import (
    ConfigDict,
    Field,
    GetJsonSchemaHandler,
    Strict,
    StringConstraints,
    TypeAdapter,
    ValidationError,
)
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import CoreSchema

from app.game.scenario import SHELTER

RepairStrategy = Literal[
    "explanation",
    "seek_confirmation",
    "convey_uncertainty",
    "show_critical_states",
    "apology",
    "denial",
]
REPAIR_STRATEGIES: tuple[str, ...] = get_args(RepairStrategy)

#: Largest building number an input may name; a number the map lacks is answered by the game
#: with a rejection ("There is no building 40."), one past this bound is a malformed input.
MAX_BUILDING_ID = 999

BuildingId = Annotated[int, Strict(), Field(ge=0, le=MAX_BUILDING_ID)]
RobotName = Annotated[str, Strict(), StringConstraints(pattern=r"^[A-Za-z][A-Za-z0-9_]{0,15}$")]
Level = Annotated[float, Strict()]

#: what each field must be, for the message of a malformed input (a test checks every field
#: of every input has one)
FIELD_MEANINGS: dict[str, str] = {
    "target": f"a building number from 0 to {MAX_BUILDING_ID} or {SHELTER!r}",
    "building": f"a building number from 0 to {MAX_BUILDING_ID}",
    "robot": "a robot name such as 'R1' (a letter, then up to 15 letters, digits or '_')",
    "level": "a number",
    "strategies": f"a list of repair strategy names, of {list(REPAIR_STRATEGIES)}",
}


class InputError(ValueError):
    """A malformed input dict (wrong kind, missing or ill-typed field)."""


class NotAParticipantInput(InputError):
    """A well-formed control input where only a participant's input may come."""


# A dataclass's `kind` is its discriminator: a keyword-only field with its one value as default
# (so `Move(3).kind == "move"`), left out of the repr. `__pydantic_config__` makes the schema
# refuse fields it does not know, and its JSON Schema require `kind`: a message must name it
# (the union is told apart by it), the default is only Python's.
def _kind_required(schema: dict[str, Any]) -> None:
    schema["required"] = [*schema.get("required", []), "kind"]


_CONFIG = ConfigDict(extra="forbid", json_schema_extra=_kind_required)


@dataclass(frozen=True, slots=True)
class Move:
    target: BuildingId | Literal["shelter"]
    kind: Literal["move"] = field(default="move", kw_only=True, repr=False)
    __pydantic_config__: ClassVar[ConfigDict] = _CONFIG

    def to_dict(self) -> dict:
        return {"kind": self.kind, "target": self.target}


@dataclass(frozen=True, slots=True)
class Search:
    kind: Literal["search"] = field(default="search", kw_only=True, repr=False)
    __pydantic_config__: ClassVar[ConfigDict] = _CONFIG

    def to_dict(self) -> dict:
        return {"kind": self.kind}


@dataclass(frozen=True, slots=True)
class Treat:
    kind: Literal["treat"] = field(default="treat", kw_only=True, repr=False)
    __pydantic_config__: ClassVar[ConfigDict] = _CONFIG

    def to_dict(self) -> dict:
        return {"kind": self.kind}


@dataclass(frozen=True, slots=True)
class ShutGas:
    kind: Literal["shut_gas"] = field(default="shut_gas", kw_only=True, repr=False)
    __pydantic_config__: ClassVar[ConfigDict] = _CONFIG

    def to_dict(self) -> dict:
        return {"kind": self.kind}


@dataclass(frozen=True, slots=True)
class Extinguish:
    """Offered for completeness: always rejected (only robots put out fires)."""

    kind: Literal["extinguish"] = field(default="extinguish", kw_only=True, repr=False)
    __pydantic_config__: ClassVar[ConfigDict] = _CONFIG

    def to_dict(self) -> dict:
        return {"kind": self.kind}


@dataclass(frozen=True, slots=True)
class Carry:
    """Offered for completeness: always rejected (only robots carry victims)."""

    kind: Literal["carry"] = field(default="carry", kw_only=True, repr=False)
    __pydantic_config__: ClassVar[ConfigDict] = _CONFIG

    def to_dict(self) -> dict:
        return {"kind": self.kind}


@dataclass(frozen=True, slots=True)
class Inquire:
    robot: RobotName
    kind: Literal["inquire"] = field(default="inquire", kw_only=True, repr=False)
    __pydantic_config__: ClassVar[ConfigDict] = _CONFIG

    def to_dict(self) -> dict:
        return {"kind": self.kind, "robot": self.robot}


@dataclass(frozen=True, slots=True)
class Instruct:
    robot: RobotName
    building: BuildingId
    kind: Literal["instruct"] = field(default="instruct", kw_only=True, repr=False)
    __pydantic_config__: ClassVar[ConfigDict] = _CONFIG

    def to_dict(self) -> dict:
        return {"kind": self.kind, "robot": self.robot, "building": self.building}


@dataclass(frozen=True, slots=True)
class SetAutonomy:
    """Control: the robot's autonomy level from this tick on (alpha = 1 - level)."""

    robot: RobotName
    level: Level
    kind: Literal["set_autonomy"] = field(default="set_autonomy", kw_only=True, repr=False)
    __pydantic_config__: ClassVar[ConfigDict] = _CONFIG

    def to_dict(self) -> dict:
        return {"kind": self.kind, "robot": self.robot, "level": self.level}


@dataclass(frozen=True, slots=True)
class SetRepair:
    """Control: the repair strategies the robot deploys from this tick on (empty: none)."""

    robot: RobotName
    #: any collection of names in a dict (a JSON list), a frozenset here
    strategies: frozenset[RepairStrategy]
    kind: Literal["set_repair"] = field(default="set_repair", kw_only=True, repr=False)
    __pydantic_config__: ClassVar[ConfigDict] = _CONFIG

    def to_dict(self) -> dict:
        return {"kind": self.kind, "robot": self.robot, "strategies": sorted(self.strategies)}


@dataclass(frozen=True, slots=True)
class Present:
    """The participant's answer to the in-game attention question ("are you still there?")."""

    kind: Literal["present"] = field(default="present", kw_only=True, repr=False)
    __pydantic_config__: ClassVar[ConfigDict] = _CONFIG

    def to_dict(self) -> dict:
        return {"kind": self.kind}


@dataclass(frozen=True, slots=True)
class Abandon:
    """Control: the game ends at this tick as a failure (reason ``abandoned``): a disconnect
    policy that counts a game left by its participant as failed."""

    kind: Literal["abandon"] = field(default="abandon", kw_only=True, repr=False)
    __pydantic_config__: ClassVar[ConfigDict] = _CONFIG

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


ParticipantInput = (
    Move | Search | Treat | ShutGas | Extinguish | Carry | Inquire | Instruct | Present
)
ControlInput = SetAutonomy | SetRepair | Abandon
Input = ParticipantInput | ControlInput
HUMAN_INPUTS = get_args(ParticipantInput)
CONTROL_INPUTS = get_args(ControlInput)
#: the ``kind`` of each input class
KIND_OF: dict[type, str] = {
    cls: cls.__dataclass_fields__["kind"].default for cls in get_args(Input)
}
_CLASS_OF: dict[str, type[Input]] = {kind: cls for cls, kind in KIND_OF.items()}
PARTICIPANT_KINDS = frozenset(KIND_OF[cls] for cls in HUMAN_INPUTS)
CONTROL_KINDS = frozenset(KIND_OF[cls] for cls in CONTROL_INPUTS)

_any_input: TypeAdapter[Input] = TypeAdapter(Annotated[Input, Field(discriminator="kind")])
_participant_input: TypeAdapter[ParticipantInput] = TypeAdapter(
    Annotated[ParticipantInput, Field(discriminator="kind")]
)
#: the JSON Schema of a participant's input (the ``input`` of the websocket's input message)
PARTICIPANT_INPUT_SCHEMA: dict[str, Any] = _participant_input.json_schema()


class ParticipantInputSchema:
    """Marks a field kept as a plain dict (checked later, by `parse_participant_input`) with the
    JSON Schema of a participant input, in the schema of the model that holds it (its input
    types among that schema's definitions): ``Annotated[dict[str, Any], ParticipantInputSchema]``."""

    @classmethod
    def __get_pydantic_json_schema__(
        cls, _schema: CoreSchema, handler: GetJsonSchemaHandler
    ) -> JsonSchemaValue:
        return handler(_participant_input.core_schema)


def repair_strategies(names: Iterable[str]) -> frozenset[RepairStrategy]:
    """`names` as the strategies of a `SetRepair`; `InputError` if one is not a known strategy."""
    chosen = frozenset(names)
    unknown = sorted(chosen - set(REPAIR_STRATEGIES), key=repr)
    if unknown:
        raise InputError(f"unknown repair strateg(ies) {unknown}; known: {list(REPAIR_STRATEGIES)}")
    return cast("frozenset[RepairStrategy]", chosen)


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _message(data: Any, exc: ValidationError, kinds: frozenset[str]) -> str:
    """One clear sentence for what is wrong with `data` (the first problem pydantic found)."""
    errors = exc.errors(include_url=False)
    first = errors[0]
    if not isinstance(data, dict):
        return f"an input must be an object, got {type(data).__name__}"
    if first["type"] in ("union_tag_invalid", "union_tag_not_found"):
        return f"unknown input kind {_shown(data.get('kind'))}; expected one of {sorted(kinds)}"
    kind = data["kind"]
    missing = sorted(str(e["loc"][1]) for e in errors if e["type"] == "missing")
    if missing:
        return f"missing field(s) for {kind!r}: {missing}"
    extra = sorted(
        str(e["loc"][1])
        for e in errors
        if e["type"] in ("unexpected_keyword_argument", "extra_forbidden")
    )
    if extra:
        return f"unexpected field(s) for {kind!r}: {extra}"
    name = str(first["loc"][1])
    value = data[name]
    names = value if isinstance(value, list | tuple | set | frozenset) else ()
    if name == "strategies" and all(isinstance(s, str) for s in names):
        try:
            repair_strategies(names)
        except InputError as problem:
            return str(problem)
    return f"{name} must be {FIELD_MEANINGS[name]}, got {_shown(value)}"


def parse_input(data: Any) -> Input:
    """The input a dict describes, participant's or control; `InputError` if it is malformed."""
    try:
        return _any_input.validate_python(data)
    except ValidationError as exc:
        raise InputError(_message(data, exc, PARTICIPANT_KINDS | CONTROL_KINDS)) from None


#: the start of an ack's ``reason`` for an input the server could not apply (a tick that failed
#: with it was run again without it); such an input changed nothing and is never replayed
NOT_APPLIED = "not applied"


def restore_input(payload: Any) -> Input:
    """A logged input (a stored ``to_dict()``) as it was applied, for a replay.

    A well-formed payload is parsed as `parse_input` does. One the schema refuses (a limit
    tightened since it was logged, or an input that reached the game by another way than
    `parse_input`) is rebuilt as recorded, if its kind and field names are an input's: the log
    is what happened, and a replay must repeat it. Anything else is an `InputError`."""
    try:
        return parse_input(payload)
    except InputError:
        kind = payload.get("kind") if isinstance(payload, dict) else None
        cls = _CLASS_OF.get(kind) if isinstance(kind, str) else None
        names = {f.name for f in fields(cls)} if cls is not None else set()
        if cls is None or set(payload) != names:
            raise
    values = {k: v for k, v in payload.items() if k != "kind"}
    if cls is SetRepair and isinstance(values["strategies"], list):
        values["strategies"] = frozenset(values["strategies"])
    return cls(**values)


def parse_participant_input(data: Any) -> ParticipantInput:
    """The participant's input a dict describes: `NotAParticipantInput` for a control input,
    `InputError` for anything else that is not a well-formed participant input."""
    kind = data.get("kind") if isinstance(data, dict) else None
    if isinstance(kind, str) and kind in CONTROL_KINDS:
        raise NotAParticipantInput(f"{kind!r} is not a participant input")
    try:
        return _participant_input.validate_python(data)
    except ValidationError as exc:
        raise InputError(_message(data, exc, PARTICIPANT_KINDS)) from None


__all__ = [
    "CONTROL_INPUTS",
    "CONTROL_KINDS",
    "FIELD_MEANINGS",
    "HUMAN_INPUTS",
    "KIND_OF",
    "MAX_BUILDING_ID",
    "NOT_APPLIED",
    "PARTICIPANT_INPUT_SCHEMA",
    "PARTICIPANT_KINDS",
    "PRESENCE_REACTION",
    "REPAIR_STRATEGIES",
    "Abandon",
    "Carry",
    "ControlInput",
    "Extinguish",
    "Input",
    "InputError",
    "Inquire",
    "Instruct",
    "Move",
    "NotAParticipantInput",
    "ParticipantInput",
    "ParticipantInputSchema",
    "Present",
    "RepairStrategy",
    "Search",
    "SetAutonomy",
    "SetRepair",
    "ShutGas",
    "Treat",
    "answer_presence",
    "parse_input",
    "parse_participant_input",
    "repair_strategies",
    "restore_input",
]
