"""The study's tables (SPEC §5, §6): participants of a protocol, their page transitions, survey
answers and trials. They extend the live schema (same metadata); migration 0002 creates them.

A participant's place is `position` in the page sequence of `app.study.flow` built from the
protocol and `condition_order`; every move is a `study_transitions` row written in the same
transaction. Trust-filter windows and autonomy changes of study trials are the live tables
`trust_windows` (with `data`: D_k, period, autonomy, repair, ...) and `autonomy_changes`.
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
from app.data.outcome_names import STORED_OUTCOMES, VISITOR_OUTCOMES
from app.data.state_machine import StateMachine

#: the phases a study trial belongs to (study_trials.phase)
TRIAL_PHASES: tuple[str, ...] = ("practice", "main")


class ParticipantStatus(enum.StrEnum):
    ACTIVE = "active"
    COMPLETED = "completed"
    EXCLUDED = "excluded"  # by an attention-check rule (on_exclusion: end) or an experimenter
    DROPPED = "dropped"
    WITHDRAWN = "withdrawn"  # the participant withdrew (their withdraw link)


_P = ParticipantStatus
#: a participant's statuses: active until they finish, are excluded, drop out or withdraw; an
#: experimenter may exclude anyone who has not withdrawn (an attention-rule exclusion too, to
#: confirm it), anyone may withdraw; a withdrawal is final
PARTICIPANT_MACHINE = StateMachine(
    "participant",
    {
        _P.ACTIVE: frozenset({_P.COMPLETED, _P.EXCLUDED, _P.DROPPED, _P.WITHDRAWN}),
        _P.COMPLETED: frozenset({_P.EXCLUDED, _P.WITHDRAWN}),
        _P.DROPPED: frozenset({_P.EXCLUDED, _P.WITHDRAWN}),
        _P.EXCLUDED: frozenset({_P.EXCLUDED, _P.WITHDRAWN}),
        _P.WITHDRAWN: frozenset(),
    },
)




class StudyParticipant(Base):
    __tablename__ = "study_participants"
    __table_args__ = (
        UniqueConstraint("study", "prolific_pid"),
        Index("ix_study_participants_study_status", "study", "status"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    code: Mapped[str] = mapped_column(String(64), unique=True)  # opaque, in every URL
    study: Mapped[str] = mapped_column(String(64))  # the protocol's name
    session_id: Mapped[int | None] = mapped_column(
        ForeignKey("participant_sessions.id"), nullable=True
    )
    seed: Mapped[int] = mapped_column(BigInteger)
    order_row: Mapped[int] = mapped_column(Integer)
    condition_order: Mapped[list[Any]] = mapped_column(JSON)
    assignment: Mapped[dict[str, Any]] = mapped_column(JSON)
    position: Mapped[int] = mapped_column(Integer, default=0)
    practice_started: Mapped[int] = mapped_column(Integer, default=0)
    practice_done: Mapped[int] = mapped_column(Integer, default=0)
    practice_probed: Mapped[int] = mapped_column(Integer, default=0)
    attention_failures: Mapped[int] = mapped_column(Integer, default=0)
    excluded: Mapped[bool] = mapped_column(Boolean, default=False)
    status: Mapped[str] = mapped_column(String(16), default=ParticipantStatus.ACTIVE)
    params: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)  # PROLIFIC_PID, ...
    prolific_pid: Mapped[str | None] = mapped_column(String(64), nullable=True)
    completion_code: Mapped[str] = mapped_column(String(64))
    reported_trust: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    grounding: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    completed_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    #: how the participation ended (app.study.protocol.outcomes); null while it goes on
    outcome: Mapped[str | None] = mapped_column(String(32), nullable=True)
    outcome_code: Mapped[str | None] = mapped_column(String(64), nullable=True)  # the code shown

    def move_to(self, status: ParticipantStatus) -> None:
        """Set the status, checked by :data:`PARTICIPANT_MACHINE` (an illegal move is an
        :class:`~app.data.state_machine.IllegalTransition` and changes nothing)."""
        PARTICIPANT_MACHINE.check(self.status, status, f"participant {self.code}")
        self.status = status


class StudyTransition(Base):
    """Every move of a participant in the page sequence (phase transitions)."""

    __tablename__ = "study_transitions"
    __table_args__ = (Index("ix_study_transitions_participant", "participant_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("study_participants.id"))
    from_position: Mapped[int | None] = mapped_column(Integer, nullable=True)
    to_position: Mapped[int] = mapped_column(Integer)
    page: Mapped[str] = mapped_column(String(64))  # slug of the page moved to
    reason: Mapped[str] = mapped_column(String(64))
    at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class SurveyAnswer(Base):
    """One answer to one item of one page (consent, surveys, preference, practice choice)."""

    __tablename__ = "survey_answers"
    # one answer per item of a page (of a practice trial, for the practice probe)
    __table_args__ = (UniqueConstraint("participant_id", "position", "trial", "item"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("study_participants.id"), index=True)
    position: Mapped[int] = mapped_column(Integer)
    page: Mapped[str] = mapped_column(String(64))
    kind: Mapped[str] = mapped_column(String(32))
    condition: Mapped[str | None] = mapped_column(String(40), nullable=True)
    trial: Mapped[int | None] = mapped_column(Integer, nullable=True)
    item: Mapped[str] = mapped_column(String(40))
    value: Mapped[str] = mapped_column(Text)
    numeric: Mapped[float | None] = mapped_column(Float, nullable=True)
    at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class StudyTrial(Base):
    """A trial played in the study: which phase, condition and slot it fills."""

    __tablename__ = "study_trials"
    __table_args__ = (UniqueConstraint("participant_id", "position", "index"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("study_participants.id"), index=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id"), unique=True)
    phase: Mapped[str] = mapped_column(String(16))  # practice | main
    position: Mapped[int] = mapped_column(Integer)  # the page it belongs to
    index: Mapped[int] = mapped_column(Integer)  # 1-based within the phase (practice) or condition
    condition: Mapped[str | None] = mapped_column(String(40), nullable=True)
    strategy: Mapped[str | None] = mapped_column(String(32), nullable=True)
    block: Mapped[int | None] = mapped_column(Integer, nullable=True)
    seed: Mapped[int] = mapped_column(BigInteger)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


#: what a page's script reports (app.study.interactions)
INTERACTION_KINDS: tuple[str, ...] = (
    "load", "hidden", "visible", "blur", "focus", "fullscreen_enter", "fullscreen_exit",
    "resize", "rtt",
)  # fmt: skip
#: what the server itself stores among them: ``admission``, the device report of the check
#: before consent (window size, median round trip in ``value``)
SERVER_INTERACTION_KINDS: tuple[str, ...] = ("admission",)
STORED_INTERACTION_KINDS: tuple[str, ...] = (*INTERACTION_KINDS, *SERVER_INTERACTION_KINDS)


class InteractionEvent(Base):
    """One interaction event of a participant's page: tab hidden/shown, blur/focus, fullscreen,
    resize, or a round-trip sample (``value`` ms), with the game's tick on a game page."""

    __tablename__ = "interaction_events"
    __table_args__ = (Index("ix_interaction_events_participant", "participant_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("study_participants.id"))
    position: Mapped[int] = mapped_column(Integer)
    page: Mapped[str] = mapped_column(String(64))
    kind: Mapped[str] = mapped_column(String(24))
    tick: Mapped[int | None] = mapped_column(Integer, nullable=True)
    value: Mapped[float | None] = mapped_column(Float, nullable=True)
    width: Mapped[int | None] = mapped_column(Integer, nullable=True)
    height: Mapped[int | None] = mapped_column(Integer, nullable=True)
    client_ms: Mapped[float | None] = mapped_column(Float, nullable=True)
    at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class VisitorOutcome(Base):
    """A visitor turned away before consent (screened out, study full): counted, nothing else.

    No identifier of the visitor is stored (they have not consented to anything): the study,
    the outcome, the rule that decided it and when."""

    __tablename__ = "visitor_outcomes"
    __table_args__ = (Index("ix_visitor_outcomes_study", "study", "outcome"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    study: Mapped[str] = mapped_column(String(64))
    outcome: Mapped[str] = mapped_column(String(32))
    reason: Mapped[str] = mapped_column(String(64))
    at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


__all__ = [
    "INTERACTION_KINDS",
    "PARTICIPANT_MACHINE",
    "SERVER_INTERACTION_KINDS",
    "STORED_INTERACTION_KINDS",
    "STORED_OUTCOMES",
    "VISITOR_OUTCOMES",
    "InteractionEvent",
    "ParticipantStatus",
    "StudyParticipant",
    "StudyTransition",
    "StudyTrial",
    "SurveyAnswer",
    "VisitorOutcome",
]
