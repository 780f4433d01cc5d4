"""The database schema (SQLAlchemy 2 declarative). Migrations in ``migrations/`` mirror it.

Portable on purpose: generic types only (JSON, not JSONB; no SQLite-only SQL), so the same
models run on SQLite (default) and PostgreSQL. Times of game events are game seconds from
trial start (floats) with the tick they happened at; wall-clock columns are UTC.
"""

from __future__ import annotations

import enum
from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column

from app.data.base import Base, utcnow
from app.data.state_machine import StateMachine


class TrialStatus(enum.StrEnum):
    """Lifecycle of a trial. Legal transitions: :data:`TRANSITIONS` (:data:`TRIAL_MACHINE`)."""

    PENDING = "pending"  # created, nobody connected yet
    RUNNING = "running"
    PAUSED = "paused"  # no participant connection open
    ENDED = "ended"  # the game reached its outcome
    INVALID = "invalid"  # paused past the limit (or never started)
    INTERRUPTED = "interrupted"  # server restarted under policy 'replace'


TRANSITIONS: dict[str, frozenset[TrialStatus]] = {
    TrialStatus.PENDING: frozenset(
        {TrialStatus.RUNNING, TrialStatus.INVALID, TrialStatus.INTERRUPTED}
    ),
    TrialStatus.RUNNING: frozenset(
        {TrialStatus.PAUSED, TrialStatus.ENDED, TrialStatus.INVALID, TrialStatus.INTERRUPTED}
    ),
    TrialStatus.PAUSED: frozenset(
        {TrialStatus.RUNNING, TrialStatus.INVALID, TrialStatus.INTERRUPTED}
    ),
    TrialStatus.ENDED: frozenset(),
    TrialStatus.INVALID: frozenset(),
    TrialStatus.INTERRUPTED: frozenset(),
}
TRIAL_MACHINE = StateMachine("trial", TRANSITIONS)


class InputSource(enum.StrEnum):
    """Who sent a logged input (``trial_inputs.source``)."""

    PARTICIPANT = "participant"
    CONTROLLER = "controller"  # the server's trial controller (autonomy, repair, abandon)


class AutonomySource(enum.StrEnum):
    """Where an autonomy change came from (``autonomy_changes.source``)."""

    INITIAL = "initial"  # the trial's starting levels
    CONTROLLER = "controller"


#: statuses of a trial that may still run (a room is kept for it)
LIVE_STATUSES = (TrialStatus.PENDING, TrialStatus.RUNNING, TrialStatus.PAUSED)


class ParticipantSession(Base):
    """One participant's visit. ``code`` is the opaque pseudonymous identifier."""

    __tablename__ = "participant_sessions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    code: Mapped[str] = mapped_column(String(64), unique=True)
    kind: Mapped[str] = mapped_column(String(16), default="demo")  # demo | study
    study_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    external_id: Mapped[str | None] = mapped_column(String(128), nullable=True)
    data: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Trial(Base):
    """One play of the game: enough to replay it exactly (seed, settings, autonomy, inputs)."""

    __tablename__ = "trials"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    token: Mapped[str] = mapped_column(String(64), unique=True)
    session_id: Mapped[int | None] = mapped_column(
        ForeignKey("participant_sessions.id"), nullable=True, index=True
    )
    kind: Mapped[str] = mapped_column(String(16), default="demo")  # demo | practice | main ...
    label: Mapped[str | None] = mapped_column(String(64), nullable=True)
    seed: Mapped[int] = mapped_column(BigInteger)
    settings: Mapped[dict[str, Any]] = mapped_column(JSON)  # GameSettings.model_dump()
    autonomy: Mapped[dict[str, Any]] = mapped_column(JSON)  # initial {robot: level}
    repair: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)  # initial {robot: [..]}
    controller: Mapped[str | None] = mapped_column(String(64), nullable=True)
    controller_config: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    #: what happens when its participant stays disconnected: ``{"grace_seconds": s | None,
    #: "action": robots | failure | invalid | end, "outcome": ...}``; null: invalid after
    #: ``live.pause_limit`` (app.live.policy)
    on_disconnect: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    status: Mapped[str] = mapped_column(String(16), default=TrialStatus.PENDING, index=True)
    status_reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    #: last tick whose rows are committed (replay target after a restart)
    tick: Mapped[int] = mapped_column(Integer, default=0)
    time: Mapped[float] = mapped_column(Float, default=0.0)
    paused_seconds: Mapped[float] = mapped_column(Float, default=0.0)  # wall s, total
    replaces_id: Mapped[int | None] = mapped_column(ForeignKey("trials.id"), nullable=True)
    replaced_by_id: Mapped[int | None] = mapped_column(ForeignKey("trials.id"), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    ended_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class TrialInput(Base):
    """Every input with the tick it applied at; ``position`` orders inputs within a tick."""

    __tablename__ = "trial_inputs"
    __table_args__ = (
        UniqueConstraint("trial_id", "seq"),
        Index("ix_trial_inputs_trial_tick", "trial_id", "tick", "position"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id"))
    seq: Mapped[int | None] = mapped_column(Integer, nullable=True)  # null for controller inputs
    source: Mapped[str] = mapped_column(String(16))  # participant | controller
    tick: Mapped[int] = mapped_column(Integer)
    time: Mapped[float] = mapped_column(Float)
    position: Mapped[int] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(32))
    payload: Mapped[dict[str, Any]] = mapped_column(JSON)  # the input's to_dict()
    accepted: Mapped[bool] = mapped_column(Boolean)
    reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    received_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))


class RelationalEventRow(Base):
    """SPEC §2 events, in log order (tick, position)."""

    __tablename__ = "relational_events"
    __table_args__ = (Index("ix_relational_events_trial_tick", "trial_id", "tick", "position"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id"))
    tick: Mapped[int] = mapped_column(Integer)
    position: Mapped[int] = mapped_column(Integer)
    time: Mapped[float] = mapped_column(Float)
    sender: Mapped[str] = mapped_column(String(16))
    receiver: Mapped[str] = mapped_column(String(16))
    type: Mapped[str] = mapped_column(String(16))
    weight: Mapped[float] = mapped_column(Float, default=1.0)
    text: Mapped[str | None] = mapped_column(Text, nullable=True)
    strategy: Mapped[str | None] = mapped_column(String(32), nullable=True)
    data: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)


class GameEventRow(Base):
    """Game actions and state changes (moves, sub-tasks, rejections, outcome...)."""

    __tablename__ = "game_events"
    __table_args__ = (Index("ix_game_events_trial_tick", "trial_id", "tick", "position"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id"))
    tick: Mapped[int] = mapped_column(Integer)
    position: Mapped[int] = mapped_column(Integer)
    time: Mapped[float] = mapped_column(Float)
    kind: Mapped[str] = mapped_column(String(32))
    actor: Mapped[str | None] = mapped_column(String(16), nullable=True)
    data: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)


class OutcomeRow(Base):
    __tablename__ = "outcomes"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id"), unique=True)
    tick: Mapped[int] = mapped_column(Integer)
    time: Mapped[float] = mapped_column(Float)
    success: Mapped[bool] = mapped_column(Boolean)
    reason: Mapped[str] = mapped_column(String(32))
    n_commands: Mapped[int] = mapped_column(Integer, default=0)  # inquire + instruct
    data: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)


class AutonomyChange(Base):
    """A robot's autonomy level and/or repair strategies from ``tick`` on."""

    __tablename__ = "autonomy_changes"
    __table_args__ = (Index("ix_autonomy_changes_trial_tick", "trial_id", "tick"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id"))
    tick: Mapped[int] = mapped_column(Integer)
    time: Mapped[float] = mapped_column(Float)
    robot: Mapped[str] = mapped_column(String(16))
    level: Mapped[float | None] = mapped_column(Float, nullable=True)
    repair: Mapped[list[Any] | None] = mapped_column(JSON(none_as_null=True), nullable=True)
    source: Mapped[str] = mapped_column(String(16), default="controller")  # initial | controller


class TrustWindow(Base):
    """One window of the online trust filter for one robot (written by a trial controller)."""

    __tablename__ = "trust_windows"
    __table_args__ = (UniqueConstraint("trial_id", "robot", "window"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id"))
    robot: Mapped[str] = mapped_column(String(16))
    window: Mapped[int] = mapped_column(Integer)
    t_start: Mapped[float] = mapped_column(Float)
    t_end: Mapped[float] = mapped_column(Float)
    tick: Mapped[int] = mapped_column(Integer)
    posterior: Mapped[list[Any]] = mapped_column(JSON)
    level: Mapped[float | None] = mapped_column(Float, nullable=True)
    data: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)


class TrialTransition(Base):
    """Every status change of a trial, with the tick it happened at and why."""

    __tablename__ = "trial_transitions"
    __table_args__ = (Index("ix_trial_transitions_trial", "trial_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id"))
    tick: Mapped[int] = mapped_column(Integer)
    from_status: Mapped[str | None] = mapped_column(String(16), nullable=True)
    to_status: Mapped[str] = mapped_column(String(16))
    reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


__all__ = [
    "LIVE_STATUSES",
    "TRANSITIONS",
    "TRIAL_MACHINE",
    "AutonomyChange",
    "AutonomySource",
    "Base",
    "GameEventRow",
    "InputSource",
    "OutcomeRow",
    "ParticipantSession",
    "RelationalEventRow",
    "Trial",
    "TrialInput",
    "TrialStatus",
    "TrialTransition",
    "TrustWindow",
    "utcnow",
]
