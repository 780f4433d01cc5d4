"""The outcomes a participant's view shows the robots achieve or fail, from the game's events.

The trust-dynamics model (app.trust.dynamics) reads a robot's messages (comply, refuse, report,
repair: relational events) and what the map shows it do (``app.trust.outcomes.Outcome``). Live,
those come from the engine's game events of the tick; offline, from the stored ``game_events``
rows of the trial, in (tick, position) order: the same events, so the same outcomes.

- ``success`` of robot R: a fire R put out (``fire_out``), a building R searched
  (``victims_revealed``), a victim R delivered to the shelter (``victim_delivered``), the gas
  leak R shut (``gas_shut``) — each shown on the map as it happens;
- ``failure`` of every robot: the game lost (``outcome`` with result failure: the explosion or
  the time limit; a game abandoned by a disconnect is not a failure the participant saw).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from app.trust.outcomes import FAILURE, SUCCESS, Outcome

#: game event kinds that are a success of their actor, when the actor is a robot
SUCCESS_EVENTS = frozenset({"fire_out", "victims_revealed", "victim_delivered", "gas_shut"})
#: outcome reasons of a lost game the participant saw
LOST = frozenset({"explosion", "time_limit"})


def seen_outcome(
    time: float, kind: str, actor: str | None, data: Mapping[str, Any], robots: Sequence[str]
) -> list[Outcome]:
    """The outcomes one game event shows (none for most events)."""
    if kind in SUCCESS_EVENTS:
        return (
            [Outcome(float(time), actor, SUCCESS)] if actor is not None and actor in robots else []
        )
    if kind == "outcome" and data.get("result") == "failure" and data.get("reason") in LOST:
        return [Outcome(float(time), r, FAILURE) for r in robots]
    return []


def seen_outcomes(
    events: Iterable[tuple[float, str, str | None, Mapping[str, Any]]], robots: Sequence[str]
) -> list[Outcome]:
    """The outcomes of game events ``(time, kind, actor, data)`` given in log order."""
    out: list[Outcome] = []
    for time, kind, actor, data in events:
        out.extend(seen_outcome(time, kind, actor, data or {}, robots))
    return out


__all__ = ["LOST", "SUCCESS_EVENTS", "seen_outcome", "seen_outcomes"]
