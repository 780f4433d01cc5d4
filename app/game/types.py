"""What a game step produces (events, messages, the outcome, one result per input) and the
names of the game's tasks, activities and victim states."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Final

from app.i18n import N_
from app.trust.events import RelationalEvent

#: the shelter, a place like a building id
SHELTER: Final = "shelter"

# robot task kinds (the sub-task kinds double as the human's activities)
SHUT = "shut_gas"
CARRY = "carry"
EXTINGUISH = "extinguish"
SEARCH = "search"
WAIT = "wait"
INSTRUCTED = "instructed"
TREAT = "treat"
SEEK = "seek_confirmation"

# agent activities
IDLE = "idle"
MOVING = "moving"
CARRYING = "carrying"

#: victim states; the human view shows `carried` as `treated` (it cannot see what robots do)
UNINJURED, INJURED, TREATED, CARRIED, DELIVERED = (
    "uninjured",
    "injured",
    "treated",
    "carried",
    "delivered",
)


@dataclass(frozen=True, slots=True)
class GameEvent:
    """An action or state change: not a message, not a relational event."""

    tick: int
    time: float
    kind: str
    actor: str | None
    data: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "tick": self.tick,
            "time": self.time,
            "kind": self.kind,
            "actor": self.actor,
            "data": self.data,
        }


@dataclass(frozen=True, slots=True)
class Message:
    """A relational event with the text the UI shows; `strategy` names the repair, if any.

    `data` carries what the text says in fields (the building, a report's task and, under
    `convey_uncertainty`, its `confidence` in [0, 1]), so nothing has to be read back from the
    text.
    """

    event: RelationalEvent
    text: str
    strategy: str | None = None
    data: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict:
        e = self.event
        return {
            "time": e.time,
            "sender": e.sender,
            "receiver": e.receiver,
            "type": e.type,
            "weight": e.weight,
            "text": self.text,
            "strategy": self.strategy,
            "data": self.data,
        }


#: why a game ended (`Outcome.reason`)
COMPLETED, EXPLOSION, TIME_LIMIT, ABANDONED = "completed", "explosion", "time_limit", "abandoned"
#: what the participant's result screen says of each (the page translates it: app/i18n)
OUTCOME_TEXTS: dict[str, str] = {
    COMPLETED: N_(
        "Every building was searched, every injured victim is in the shelter and the gas leak "
        "is shut down."
    ),
    EXPLOSION: N_("The gas leak exploded before it was shut down."),
    TIME_LIMIT: N_("Time ran out before the mission was complete."),
    ABANDONED: N_("The game ended because you were away for too long."),
}


@dataclass(frozen=True, slots=True)
class Outcome:
    success: bool
    reason: str  # COMPLETED, EXPLOSION, TIME_LIMIT or ABANDONED (a disconnect policy)
    tick: int
    time: float

    @property
    def result(self) -> str:
        return "success" if self.success else "failure"

    def to_dict(self) -> dict:
        return {"result": self.result, "reason": self.reason, "tick": self.tick, "time": self.time}


@dataclass(frozen=True, slots=True)
class InputResult:
    """What became of one input of a step: applied, or rejected with the reason."""

    input: Any  # an app.game.inputs.Input
    reason: str | None = None

    @property
    def applied(self) -> bool:
        return self.reason is None


@dataclass(slots=True)
class StepResult:
    """One tick: what happened, and `inputs` (one `InputResult` per input, in input order)."""

    tick: int
    time: float
    relational_events: list[RelationalEvent]
    game_events: list[GameEvent]
    messages: list[Message]
    outcome: Outcome | None
    inputs: list[InputResult] = field(default_factory=list)


__all__ = [
    "ABANDONED",
    "CARRIED",
    "CARRY",
    "CARRYING",
    "COMPLETED",
    "DELIVERED",
    "EXPLOSION",
    "EXTINGUISH",
    "IDLE",
    "INJURED",
    "INSTRUCTED",
    "MOVING",
    "OUTCOME_TEXTS",
    "SEARCH",
    "SEEK",
    "SHELTER",
    "SHUT",
    "TIME_LIMIT",
    "TREAT",
    "TREATED",
    "UNINJURED",
    "WAIT",
    "GameEvent",
    "InputResult",
    "Message",
    "Outcome",
    "StepResult",
]
