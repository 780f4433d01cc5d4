"""The relational event vocabulary shared by the game, the trust model and the data layer (SPEC §2)."""

from __future__ import annotations

from dataclasses import dataclass

from app.constants import ROBOTS as ROBOTS  # the team, for the modules that speak of events

HUMAN = "H"

INQUIRE = "inquire"
INSTRUCT = "instruct"
REPORT = "report"
COMPLY = "comply"
REFUSE = "refuse"
REPAIR = "repair"

#: Types the human sends; these are the modelled (hazard-bearing) events.
MODELLED_TYPES: tuple[str, ...] = (INQUIRE, INSTRUCT)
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
