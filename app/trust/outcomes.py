"""What the participant's view shows a robot do: the outcomes the trust-dynamics model reads.

Two sources. A robot's messages to the human are relational events already (``comply``,
``refuse``, ``report``, ``repair``: app.trust.events); what the human sees a robot achieve or
fail on the map is not a message, so it comes as an ``Outcome`` (``success``: a fire out, a
building searched, a victim delivered, the gas shut by the robot; ``failure``: the trial lost,
or a robot seen failing). ``outcome_kind`` maps a relational event to its kind (None: not an
outcome).

What the view shows a robot do between outcomes is an ``Exposure``: `seconds` of a stretch
ending at `time` during which the robot was seen *idle* — heading for, or standing at, a
building that needs nobody as far as the view tells (app.autonomy.seen.IdleWatch computes it
from the human view, live and in a replay of a stored trial).
"""

from __future__ import annotations

from dataclasses import dataclass

from app.trust.events import COMPLY, HUMAN, REFUSE, REPAIR, REPORT, RelationalEvent

SUCCESS = "success"
FAILURE = "failure"
#: every outcome kind, in the order of the model's gains
OUTCOME_KINDS: tuple[str, ...] = (SUCCESS, FAILURE, COMPLY, REFUSE, REPORT, REPAIR)
#: the kinds that arrive as Outcome (the others are robot messages)
SEEN_KINDS: tuple[str, ...] = (SUCCESS, FAILURE)


@dataclass(frozen=True, slots=True)
class Outcome:
    """`robot` was seen to `kind` (success | failure) at `time` s from the trial start."""

    time: float
    robot: str
    kind: str

    def __post_init__(self) -> None:
        if self.kind not in SEEN_KINDS:
            raise ValueError(f"outcome kind must be one of {SEEN_KINDS}, got {self.kind!r}")


@dataclass(frozen=True, slots=True)
class Exposure:
    """`robot` was seen idle for `seconds` of the stretch ending at `time` (s from the start)."""

    time: float
    robot: str
    seconds: float

    def __post_init__(self) -> None:
        if not self.seconds >= 0:
            raise ValueError(f"an exposure's seconds must be non-negative, got {self.seconds}")


def outcome_kind(event: RelationalEvent, human: str = HUMAN) -> str | None:
    """The outcome kind of a robot's message to the human, or None."""
    if event.receiver != human or event.type not in (COMPLY, REFUSE, REPORT, REPAIR):
        return None
    return event.type


__all__ = [
    "FAILURE",
    "OUTCOME_KINDS",
    "SEEN_KINDS",
    "SUCCESS",
    "Exposure",
    "Outcome",
    "outcome_kind",
]
