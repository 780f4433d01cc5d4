"""Queries of the live monitor: one study's participants with their last move, trial counts,
newest trial and interaction events, in a handful of aggregate queries, and a cheap stamp that
changes whenever any of them would."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from datetime import datetime
from typing import Any, NamedTuple

from sqlalchemy import case, func, select
from sqlalchemy.orm import Session

from app.data.models import OutcomeRow, Trial, TrialTransition
from app.data.study_models import (
    InteractionEvent,
    StudyParticipant,
    StudyTransition,
    StudyTrial,
    VisitorOutcome,
)


class PlayedRow(NamedTuple):
    """A participant's trials with an outcome (a replaced trial counts by its replacement)."""

    participant_id: int
    trials: int
    successes: int


class NewestTrialRow(NamedTuple):
    """The trial of a participant's newest study trial."""

    participant_id: int
    token: str
    status: str


class InteractionRow(NamedTuple):
    participant_id: int
    kind: str
    page: str
    client_ms: float | None
    value: float | None


def participants(session: Session, name: str) -> Sequence[StudyParticipant]:
    """The study's participants, in the order they entered."""
    return session.scalars(
        select(StudyParticipant).where(StudyParticipant.study == name).order_by(StudyParticipant.id)
    ).all()


def last_moves(session: Session, name: str) -> dict[int, datetime]:
    """Participant id -> the time of their last move between pages."""
    return {
        int(pid): at
        for pid, at in session.execute(
            select(StudyTransition.participant_id, func.max(StudyTransition.at))
            .join(StudyParticipant, StudyParticipant.id == StudyTransition.participant_id)
            .where(StudyParticipant.study == name)
            .group_by(StudyTransition.participant_id)
        )
    }


def played(session: Session, name: str) -> list[PlayedRow]:
    return [
        PlayedRow(int(pid), int(n or 0), int(wins or 0))
        for pid, n, wins in session.execute(
            select(
                StudyTrial.participant_id,
                func.count(OutcomeRow.id),
                func.sum(case((OutcomeRow.success.is_(True), 1), else_=0)),
            )
            .join(StudyParticipant, StudyParticipant.id == StudyTrial.participant_id)
            .join(Trial, Trial.id == StudyTrial.trial_id)
            .join(OutcomeRow, OutcomeRow.trial_id == func.coalesce(Trial.replaced_by_id, Trial.id))
            .where(StudyParticipant.study == name)
            .group_by(StudyTrial.participant_id)
        )
    ]


def newest_trials(session: Session, name: str) -> list[NewestTrialRow]:
    newest = (
        select(func.max(StudyTrial.id))
        .join(StudyParticipant, StudyParticipant.id == StudyTrial.participant_id)
        .where(StudyParticipant.study == name)
        .group_by(StudyTrial.participant_id)
    )
    return [
        NewestTrialRow(*row)
        for row in session.execute(
            select(StudyTrial.participant_id, Trial.token, Trial.status)
            .join(Trial, Trial.id == StudyTrial.trial_id)
            .where(StudyTrial.id.in_(newest))
        )
    ]


def interactions(session: Session, name: str, kinds: Iterable[str]) -> list[InteractionRow]:
    """The study's interaction events of ``kinds``, per participant in the order logged."""
    return [
        InteractionRow(*row)
        for row in session.execute(
            select(
                InteractionEvent.participant_id,
                InteractionEvent.kind,
                InteractionEvent.page,
                InteractionEvent.client_ms,
                InteractionEvent.value,
            )
            .join(StudyParticipant, StudyParticipant.id == InteractionEvent.participant_id)
            .where(StudyParticipant.study == name, InteractionEvent.kind.in_(tuple(kinds)))
            .order_by(InteractionEvent.participant_id, InteractionEvent.id)
        )
    ]


def visitor_counts(session: Session, name: str) -> dict[str, int]:
    """Visitors of the study who did not become participants, per outcome."""
    return {
        outcome: int(n)
        for outcome, n in session.execute(
            select(VisitorOutcome.outcome, func.count(VisitorOutcome.id))
            .where(VisitorOutcome.study == name)
            .group_by(VisitorOutcome.outcome)
        )
    }


def study_stamp(session: Session, name: str) -> tuple[Any, ...]:
    """A value that changes whenever the reads above would: aggregates the database computes
    over the study's participants (no rows loaded) and the newest ids of the tables the reads
    join (index look-ups)."""
    counts = session.execute(
        select(
            func.count(StudyParticipant.id),
            func.max(StudyParticipant.updated_at),
            func.sum(StudyParticipant.position),
            func.sum(StudyParticipant.id * func.length(StudyParticipant.status)),
            func.sum(StudyParticipant.order_row),
        ).where(StudyParticipant.study == name)
    ).one()
    newest = tuple(
        session.scalar(select(func.max(column)))
        for column in (
            StudyTransition.id,
            StudyTrial.id,
            OutcomeRow.id,
            TrialTransition.id,
            VisitorOutcome.id,
            InteractionEvent.id,
        )
    )
    return (*counts, *newest)


__all__ = [
    "InteractionRow",
    "NewestTrialRow",
    "PlayedRow",
    "interactions",
    "last_moves",
    "newest_trials",
    "participants",
    "played",
    "study_stamp",
    "visitor_counts",
]
