"""The relational event vocabulary shared by the game, the trust model and the data layer (SPEC §2)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from app.constants import ROBOTS as ROBOTS  # the team, for the modules that speak of events

HUMAN = "H"

INQUIRE = "inquire"
INSTRUCT = "instruct"
REPORT = "report"
COMPLY = "comply"
REFUSE = "refuse"
REPAIR = "repair"

#: The human's commands to a robot ("Status?" and "Go to building X"): the types the human
#: sends, and what every count of "commands" counts.
COMMAND_TYPES: tuple[str, ...] = (INQUIRE, INSTRUCT)
#: The modelled (hazard-bearing) events are the commands.
MODELLED_TYPES: tuple[str, ...] = COMMAND_TYPES
#: Types a robot sends; exogenous: they move the statistics but carry no hazard.
ROBOT_TYPES: tuple[str, ...] = (REPORT, COMPLY, REFUSE, REPAIR)
EVENT_TYPES: tuple[str, ...] = MODELLED_TYPES + ROBOT_TYPES


@dataclass(frozen=True, slots=True)
class RelationalEvent:
    """One message: `time` in seconds from trial start, `weight` 1 unless stated."""

    time: float
    sender: str
    receiver: str
    type: str
    weight: float = 1.0


def is_command(event: RelationalEvent) -> bool:
    """Whether `event` is one of the human's commands to a robot."""
    return event.sender == HUMAN and event.type in COMMAND_TYPES


def is_command_message(message: Mapping[str, Any]) -> bool:
    """`is_command` for a message as the human view holds it (a dict)."""
    return message.get("sender") == HUMAN and message.get("type") in COMMAND_TYPES


def count_commands(events: Iterable[RelationalEvent]) -> int:
    """How many of `events` are the human's commands."""
    return sum(1 for e in events if is_command(e))


def check_window_end(time: float, window_start: float, last_event: float) -> None:
    """A window ends after it started and not before its last event (ValueError otherwise)."""
    if time < last_event or time <= window_start:
        raise ValueError(
            f"window end {time} must be after the window start {window_start} "
            f"and the last event {last_event}"
        )
