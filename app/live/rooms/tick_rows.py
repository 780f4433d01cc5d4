"""The rows a room's tick stages for the writer: pure builders, one per kind of row.

Each function adds rows to a :class:`~app.live.storage.writer.WriteSet` and returns what the room needs
back (the acks to send once committed, the number of commands). None of them touches the room:
they are functions of the trial id, the queued inputs and the engine's step result.
"""

from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING, Any

from app.data.models import (
    AutonomyChange,
    AutonomySource,
    GameEventRow,
    OutcomeRow,
    RelationalEventRow,
    Trial,
    TrialInput,
    TrialTransition,
    TrustWindow,
)
from app.game.inputs import SetAutonomy, SetRepair
from app.i18n import Message
from app.live.rooms import messages as p
from app.live.rooms.input_gate import Pending
from app.live.storage.writer import WriteSet
from app.trust.events import is_command

if TYPE_CHECKING:
    from app.game.types import Outcome, StepResult


def _input_row(
    trial_id: int, q: Pending, k: int, t: float, position: int, accepted: bool, reason: str | None
) -> dict[str, Any]:
    return {
        "trial_id": trial_id,
        "seq": q.seq,
        "source": q.source,
        "tick": k,
        "time": t,
        "position": position,
        "kind": q.input.kind,
        "payload": q.input.to_dict(),
        "accepted": accepted,
        "reason": reason,
        "received_at": q.received_at,
    }


def _autonomy_row(
    trial_id: int, control: SetAutonomy | SetRepair, k: int, t: float
) -> dict[str, Any]:
    return {
        "trial_id": trial_id,
        "tick": k,
        "time": t,
        "robot": control.robot,
        "level": control.level if isinstance(control, SetAutonomy) else None,
        "repair": sorted(control.strategies) if isinstance(control, SetRepair) else None,
        "source": AutonomySource.CONTROLLER,
    }


def stage_inputs(
    batch: WriteSet, trial_id: int, pending: list[Pending], result: StepResult
) -> list[p.AckMessage]:
    """The tick's inputs with the engine's answer to each; the participant's acks.

    The engine answers every input, in input order: applied, or rejected with the reason. An
    applied control input is also an ``autonomy_changes`` row.
    """
    k, t = result.tick, result.time
    acks: list[p.AckMessage] = []
    for position, (q, answer) in enumerate(zip(pending, result.inputs, strict=True)):
        reason, accepted = answer.reason, answer.applied
        batch.insert(TrialInput, _input_row(trial_id, q, k, t, position, accepted, reason))
        if q.seq is not None:
            acks.append(p.AckMessage(seq=q.seq, tick=k, accepted=accepted, reason=reason))
        elif accepted and isinstance(q.input, SetAutonomy | SetRepair):
            batch.insert(AutonomyChange, _autonomy_row(trial_id, q.input, k, t))
    return acks


def stage_not_applied(
    batch: WriteSet,
    trial_id: int,
    inputs: list[Pending],
    k: int,
    t: float,
    first_position: int,
    error: str,
) -> list[p.AckMessage]:
    """Inputs dropped from a failed tick that ran again: logged and acked as not applied."""
    # starts with p.NOT_APPLIED (a literal here, for the catalog)
    reason = Message("not applied: the server could not apply this input ({error})", error=error)
    acks = []
    for position, q in enumerate(inputs, start=first_position):
        batch.insert(TrialInput, _input_row(trial_id, q, k, t, position, False, reason))
        if q.seq is not None:
            acks.append(p.AckMessage(seq=q.seq, tick=k, accepted=False, reason=reason))
    return acks


def stage_events(batch: WriteSet, trial_id: int, result: StepResult) -> int:
    """The tick's relational and game events; returns how many of them are commands."""
    k = result.tick
    n_commands = 0
    for position, m in enumerate(result.messages):
        e = m.event
        if is_command(e):
            n_commands += 1
        batch.insert(
            RelationalEventRow,
            {
                "trial_id": trial_id,
                "tick": k,
                "position": position,
                "time": e.time,
                "sender": e.sender,
                "receiver": e.receiver,
                "type": e.type,
                "weight": e.weight,
                "text": m.text,
                "strategy": m.strategy,
                "data": m.data,
            },
        )
    for position, g in enumerate(result.game_events):
        batch.insert(
            GameEventRow,
            {
                "trial_id": trial_id,
                "tick": g.tick,
                "position": position,
                "time": g.time,
                "kind": g.kind,
                "actor": g.actor,
                "data": g.data,
            },
        )
    return n_commands


def stage_outcome(
    batch: WriteSet, trial_id: int, outcome: Outcome, data: dict[str, Any], n_commands: int
) -> None:
    batch.insert(
        OutcomeRow,
        {
            "trial_id": trial_id,
            "tick": outcome.tick,
            "time": outcome.time,
            "success": outcome.success,
            "reason": outcome.reason,
            "n_commands": n_commands,
            "data": data,
        },
    )


def stage_windows(batch: WriteSet, trial_id: int, k: int, windows: list[dict[str, Any]]) -> None:
    """The trust-filter windows the controller recorded during tick ``k``."""
    for w in windows:
        batch.insert(TrustWindow, {"trial_id": trial_id, "tick": k, **w})


def stage_transition(
    batch: WriteSet,
    trial_id: int,
    *,
    tick: int,
    old: str,
    new: str,
    reason: str | None,
    at: datetime,
    values: dict[str, Any],
) -> None:
    """A status change: the trial's row updated with ``values``, and its transition logged."""
    batch.update(Trial, trial_id, **values)
    batch.insert(
        TrialTransition,
        {
            "trial_id": trial_id,
            "tick": tick,
            "from_status": old,
            "to_status": new,
            "reason": reason,
            "at": at,
        },
    )


__all__ = [
    "stage_events",
    "stage_inputs",
    "stage_not_applied",
    "stage_outcome",
    "stage_transition",
    "stage_windows",
]
