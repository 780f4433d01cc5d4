"""The human view's shape (``Game.human_view()``, docs/engine.md "Human view") as pydantic models.

The view itself is built as plain dicts (``views.py``, kept up to date by ``view_cache``); these
models are its schema, from which the browser client's types are generated
(``scripts/js_types.py`` -> ``types/wire.d.ts``). ``tests/game/test_view_schema.py`` validates
the view of whole trials against them every tick (strict, no key more or less), so the schema
cannot drift from the view the client is sent.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field


class _View(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class Point(_View):
    x: float
    y: float


class VictimView(_View):
    id: int
    #: a carried victim shows as treated (the human cannot see what robots do)
    state: Literal["uninjured", "injured", "treated", "delivered"]


class BuildingView(_View):
    id: int
    x: float
    y: float
    fire: bool
    searched: bool
    #: its victims once searched, else null
    victims: list[VictimView] | None


class GasView(_View):
    """The gas leak as the participant knows it (or, shown, as it is)."""

    building: int
    density: float | None
    as_of: float | None
    shut: bool
    source: str


class HumanAgentView(_View):
    x: float
    y: float
    location: int | str | None
    action: str
    target: int | str | None
    progress: float | None
    remaining: float | None


class ActionState(_View):
    """Whether an action can apply now, and the engine's reason when not."""

    ok: bool
    reason: str | None


class MoveState(ActionState):
    target: int | str


class ActionsView(_View):
    move: list[MoveState]
    search: ActionState
    treat: ActionState
    shut_gas: ActionState
    inquire: ActionState
    instruct: ActionState


class MessageView(_View):
    """One message of the log: a relational event with the text the page shows."""

    time: float
    sender: str
    receiver: str
    type: str
    weight: float
    text: str
    strategy: str | None
    data: dict[str, Any]


class RejectedInput(_View):
    time: float
    input: dict[str, Any]
    reason: str


class OutcomeView(_View):
    result: Literal["success", "failure"]
    reason: str
    tick: int
    time: float


class PresenceView(_View):
    """The open attention question ("are you still there?")."""

    index: int
    since: float
    until: float


class HumanView(_View):
    """What the participant's page is sent: the state message's ``view``; a tick's ``patch``
    holds the keys of it that changed."""

    #: the view's schema version (views.SCHEMA); BaseModel has a ``schema`` of its own
    schema_: int = Field(alias="schema")
    tick: int
    time: float
    time_left: float
    time_limit: float
    tick_rate: float
    map_size: float
    building_size: float
    robots: list[str]
    #: the commands to a robot (input kinds) and how the log words each
    commands: dict[str, str]
    shelter: Point
    buildings: list[BuildingView]
    delivered: int
    gas: GasView | None
    positions: dict[str, Point]
    human: HumanAgentView
    actions: ActionsView
    messages: list[MessageView]
    last_rejected: RejectedInput | None
    outcome: OutcomeView | None
    presence: PresenceView | None


__all__ = [
    "ActionState",
    "ActionsView",
    "BuildingView",
    "GasView",
    "HumanAgentView",
    "HumanView",
    "MessageView",
    "MoveState",
    "OutcomeView",
    "Point",
    "PresenceView",
    "RejectedInput",
    "VictimView",
]
