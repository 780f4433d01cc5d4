"""The export's streamed reads: one trial's log rows at a time, through the
``(trial_id, tick, position)`` indexes, as named records (memory stays flat in the number of
rows). Core rows, not ORM objects: the ORM's row processing would double the cost.

Each record's fields are, in order, the exported file's columns after ``trial``
(``tests/export`` checks the names against :mod:`app.data.export.columns`) where the file
shows them as stored.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from datetime import datetime
from typing import Any, NamedTuple

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.data.models import (
    AutonomyChange,
    GameEventRow,
    OutcomeRow,
    RelationalEventRow,
    Trial,
    TrialInput,
    TrustWindow,
)
from app.data.synthetic_models import LatentTrustRow


class EventRecord(NamedTuple):
    time: float
    sender: str
    receiver: str
    type: str
    weight: float
    tick: int
    position: int
    text: str | None
    strategy: str | None


class InputRecord(NamedTuple):
    tick: int
    position: int
    time: float
    seq: int | None
    source: str
    kind: str
    accepted: bool
    reason: str | None
    payload: Any
    received_at: datetime | None


class GameEventRecord(NamedTuple):
    tick: int
    position: int
    time: float
    kind: str
    actor: str | None
    data: dict[str, Any] | None


class WindowRecord(NamedTuple):
    robot: str
    window: int
    t_start: float
    t_end: float
    tick: int
    posterior: list[float]
    level: float | None
    data: dict[str, Any] | None


class LatentRecord(NamedTuple):
    robot: str
    window: int
    t_start: float
    t_end: float
    trust_mean: float
    trust_end: float
    data: dict[str, Any] | None


class AutonomyRecord(NamedTuple):
    tick: int
    time: float
    robot: str
    level: float
    repair: list[str] | None
    source: str


class GameRecord(NamedTuple):
    """What replays a trial's game: its columns at tick 0, its last committed tick, its
    outcome's tick (None: no outcome) and its controller with the controller's configuration
    (the live filter's window)."""

    seed: int
    settings: dict[str, Any]
    autonomy: dict[str, Any]
    repair: dict[str, Any] | None
    tick: int
    outcome_tick: int | None
    controller: str | None
    controller_config: dict[str, Any] | None


class AppliedInput(NamedTuple):
    """A logged input as a replay needs it (app.game.stored.applied_inputs)."""

    tick: int
    reason: str | None
    payload: Any


_e, _i, _g, _w, _lt, _a = (
    RelationalEventRow, TrialInput, GameEventRow, TrustWindow, LatentTrustRow, AutonomyChange,
)  # fmt: skip
_EVENTS = select(
    _e.time, _e.sender, _e.receiver, _e.type, _e.weight, _e.tick, _e.position, _e.text, _e.strategy
).order_by(_e.tick, _e.position, _e.id)
_INPUTS = select(
    _i.tick, _i.position, _i.time, _i.seq, _i.source, _i.kind, _i.accepted, _i.reason,
    _i.payload, _i.received_at,
).order_by(_i.tick, _i.position, _i.id)  # fmt: skip
_GAME_EVENTS = select(_g.tick, _g.position, _g.time, _g.kind, _g.actor, _g.data).order_by(
    _g.tick, _g.position, _g.id
)
_WINDOWS = select(
    _w.robot, _w.window, _w.t_start, _w.t_end, _w.tick, _w.posterior, _w.level, _w.data
).order_by(_w.window, _w.robot)
_LATENT = select(
    _lt.robot, _lt.window, _lt.t_start, _lt.t_end, _lt.trust_mean, _lt.trust_end, _lt.data
).order_by(_lt.window, _lt.robot)
_AUTONOMY = select(_a.tick, _a.time, _a.robot, _a.level, _a.repair, _a.source).order_by(
    _a.tick, _a.robot, _a.id
)


_GAME = select(
    Trial.seed,
    Trial.settings,
    Trial.autonomy,
    Trial.repair,
    Trial.tick,
    OutcomeRow.tick,
    Trial.controller,
    Trial.controller_config,
).outerjoin(OutcomeRow, OutcomeRow.trial_id == Trial.id)
_SEEN = select(_g.time, _g.kind, _g.actor, _g.data).order_by(_g.tick, _g.position, _g.id)
_APPLIED = select(_i.tick, _i.reason, _i.payload).order_by(_i.tick, _i.position, _i.id)


def _rows(session: Session, query: Any, column: Any, trial_id: int, record: Any) -> Iterator[Any]:
    for row in session.connection().execute(query.where(column == trial_id)):
        yield record._make(row)


def events(session: Session, trial_id: int) -> Iterator[EventRecord]:
    """The trial's relational events in log order."""
    return _rows(session, _EVENTS, _e.trial_id, trial_id, EventRecord)


def inputs(session: Session, trial_id: int) -> Iterator[InputRecord]:
    """The trial's inputs in the order applied."""
    return _rows(session, _INPUTS, _i.trial_id, trial_id, InputRecord)


def game_events(session: Session, trial_id: int) -> Iterator[GameEventRecord]:
    return _rows(session, _GAME_EVENTS, _g.trial_id, trial_id, GameEventRecord)


def windows(session: Session, trial_id: int) -> Iterator[WindowRecord]:
    """The trial's trust-filter windows, by window and robot."""
    return _rows(session, _WINDOWS, _w.trial_id, trial_id, WindowRecord)


def latent_trust(session: Session, trial_id: int) -> Iterator[LatentRecord]:
    """A synthetic participant's latent trust per window, by window and robot."""
    return _rows(session, _LATENT, _lt.trial_id, trial_id, LatentRecord)


def autonomy(session: Session, trial_id: int) -> Iterator[AutonomyRecord]:
    """The trial's autonomy changes by tick and robot."""
    return _rows(session, _AUTONOMY, _a.trial_id, trial_id, AutonomyRecord)


def game(session: Session, trial_id: int) -> GameRecord | None:
    """The trial's game to replay (None: no such trial)."""
    row = session.connection().execute(_GAME.where(Trial.id == trial_id)).first()
    return GameRecord._make(row) if row is not None else None


class KindEventRecord(NamedTuple):
    time: float
    kind: str
    actor: str | None
    data: dict[str, Any] | None


def game_events_of_kinds(
    session: Session, trial_id: int, kinds: Collection[str]
) -> Iterator[KindEventRecord]:
    """The trial's game events of `kinds` in log order."""
    query = _SEEN.where(_g.kind.in_(tuple(kinds)))
    return _rows(session, query, _g.trial_id, trial_id, KindEventRecord)


def applied_inputs(session: Session, trial_id: int) -> Iterator[AppliedInput]:
    """The trial's logged inputs in the order applied, as a replay needs them."""
    return _rows(session, _APPLIED, _i.trial_id, trial_id, AppliedInput)


__all__ = [
    "AppliedInput",
    "AutonomyRecord",
    "EventRecord",
    "GameEventRecord",
    "GameRecord",
    "InputRecord",
    "KindEventRecord",
    "LatentRecord",
    "WindowRecord",
    "applied_inputs",
    "autonomy",
    "events",
    "game",
    "game_events",
    "game_events_of_kinds",
    "inputs",
    "latent_trust",
    "windows",
]
