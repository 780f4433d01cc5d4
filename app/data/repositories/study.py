"""Queries on a study's participants, their answers and the trials they play."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from datetime import datetime
from typing import Any, NamedTuple

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from app.data.base import aware, utcnow
from app.data.models import (
    LIVE_STATUSES,
    AutonomyChange,
    GameEventRow,
    OutcomeRow,
    ParticipantSession,
    RelationalEventRow,
    Trial,
    TrialInput,
    TrustWindow,
)
from app.data.study_models import (
    InteractionEvent,
    ParticipantStatus,
    StudyParticipant,
    StudyTransition,
    StudyTrial,
    SurveyAnswer,
    VisitorOutcome,
)


class AnswerValue(NamedTuple):
    """One answer's trial (None off a trial's page), item and numeric value (None for text)."""

    trial: int | None
    item: str
    numeric: float | None


#: the per-trial log tables erased with a participant's data (the trial rows stay, emptied of
#: content)
TRIAL_LOGS = (TrialInput, RelationalEventRow, GameEventRow, OutcomeRow, AutonomyChange, TrustWindow)


def participant_by_code(session: Session, study: str, code: str) -> StudyParticipant | None:
    return session.scalar(
        select(StudyParticipant).where(
            StudyParticipant.code == code, StudyParticipant.study == study
        )
    )


def participant(session: Session, participant_id: int) -> StudyParticipant | None:
    return session.get(StudyParticipant, participant_id)


def participant_anywhere(session: Session, code: str) -> StudyParticipant | None:
    """The participant of ``code`` in whichever study (codes are unique across studies)."""
    return session.scalar(select(StudyParticipant).where(StudyParticipant.code == code))


def study_of_code(session: Session, code: str) -> str | None:
    """The study of the participant of ``code``, if there is one."""
    return session.scalar(select(StudyParticipant.study).where(StudyParticipant.code == code))


def study_of_participant(session: Session, participant_id: int) -> str | None:
    return session.scalar(
        select(StudyParticipant.study).where(StudyParticipant.id == participant_id)
    )


def participant_by_pid(session: Session, study: str, pid: str) -> StudyParticipant | None:
    """The participant of recruitment id ``pid`` (PROLIFIC_PID) in the study, if any."""
    return session.scalar(
        select(StudyParticipant).where(
            StudyParticipant.study == study, StudyParticipant.prolific_pid == pid
        )
    )


def studies_with_pid(session: Session, studies: Iterable[str], pid: str) -> Sequence[str]:
    """Which of ``studies`` recruitment id ``pid`` took part in."""
    return session.scalars(
        select(StudyParticipant.study).where(
            StudyParticipant.study.in_(tuple(studies)), StudyParticipant.prolific_pid == pid
        )
    ).all()


def entries_since(session: Session, study: str, since: datetime) -> int:
    """How many participants entered the study since ``since``."""
    return int(
        session.scalar(
            select(func.count())
            .select_from(StudyParticipant)
            .where(StudyParticipant.study == study, StudyParticipant.created_at >= since)
        )
        or 0
    )


def active_participants(
    session: Session, study: str, *, seen_before: datetime | None = None, code: str | None = None
) -> Sequence[StudyParticipant]:
    """The study's active participants (last seen before ``seen_before``; of ``code``)."""
    q = select(StudyParticipant).where(
        StudyParticipant.study == study, StudyParticipant.status == ParticipantStatus.ACTIVE
    )
    if seen_before is not None:
        q = q.where(StudyParticipant.updated_at < seen_before)
    if code is not None:
        q = q.where(StudyParticipant.code == code)
    return session.scalars(q).all()


def live_trial_count(session: Session, study: str) -> int:
    """The study's trials pending, running or paused (a replaced one counted once)."""
    return int(
        session.scalar(
            select(func.count())
            .select_from(StudyTrial)
            .join(StudyParticipant, StudyParticipant.id == StudyTrial.participant_id)
            .join(Trial, Trial.id == StudyTrial.trial_id)
            .where(
                StudyParticipant.study == study,
                Trial.replaced_by_id.is_(None),
                Trial.status.in_(LIVE_STATUSES),
            )
        )
        or 0
    )


def last_transition_reason(session: Session, participant_id: int) -> str | None:
    """The reason of the participant's newest transition."""
    return session.scalar(
        select(StudyTransition.reason)
        .where(StudyTransition.participant_id == participant_id)
        .order_by(StudyTransition.id.desc())
        .limit(1)
    )


def order_counts(
    session: Session, study: str, n_rows: int, *, active_since: datetime
) -> tuple[list[int], list[int]]:
    """Per row of the counterbalancing square: participants completed, and active since
    ``active_since`` (older active ones count as dropouts)."""
    completed, active = [0] * n_rows, [0] * n_rows
    for order_row, status, updated in session.execute(
        select(
            StudyParticipant.order_row, StudyParticipant.status, StudyParticipant.updated_at
        ).where(StudyParticipant.study == study)
    ):
        if not 0 <= order_row < n_rows:
            continue
        if status == ParticipantStatus.COMPLETED:
            completed[order_row] += 1
        elif status == ParticipantStatus.ACTIVE and aware(updated) >= active_since:
            active[order_row] += 1
    return completed, active


def label_counts(
    session: Session, study: str, order_row: int, n_rows: int, *, active_since: datetime
) -> list[int]:
    """Per label row (the assignment's ``label_row``), the participants of condition order
    `order_row` completed or active since ``active_since`` (as :func:`order_counts`)."""
    load = [0] * n_rows
    for assignment, status, updated in session.execute(
        select(
            StudyParticipant.assignment, StudyParticipant.status, StudyParticipant.updated_at
        ).where(StudyParticipant.study == study, StudyParticipant.order_row == order_row)
    ):
        row = int((assignment or {}).get("label_row", 0))
        counted = status == ParticipantStatus.COMPLETED or (
            status == ParticipantStatus.ACTIVE and aware(updated) >= active_since
        )
        if counted and 0 <= row < n_rows:
            load[row] += 1
    return load


def insert_participant(
    session: Session,
    *,
    study: str,
    code: str,
    seed: int,
    order_row: int,
    assignment: dict[str, Any],
    condition_order: Sequence[str],
    params: Mapping[str, str],
    completion_code: str,
    first_page: str,
) -> StudyParticipant:
    """A new participant at position 0, with their session and the 'entered' transition."""
    pid = params.get("PROLIFIC_PID")
    now = utcnow()
    visit = ParticipantSession(code=code, kind="study", external_id=pid, data={"study": study})
    session.add(visit)
    session.flush()
    row = StudyParticipant(
        code=code,
        session_id=visit.id,
        study=study,
        seed=seed,
        order_row=order_row,
        condition_order=list(condition_order),
        assignment=assignment,
        position=0,
        practice_started=0,
        practice_done=0,
        practice_probed=0,
        attention_failures=0,
        excluded=False,
        status=ParticipantStatus.ACTIVE,
        params=dict(params),
        prolific_pid=pid,
        completion_code=completion_code,
        created_at=now,
        updated_at=now,
    )
    session.add(row)
    session.flush()
    session.add(
        StudyTransition(
            participant_id=row.id,
            from_position=None,
            to_position=0,
            page=first_page,
            reason="entered",
            at=now,
        )
    )
    return row


def add_answers(
    session: Session,
    participant_id: int,
    *,
    position: int,
    page: str,
    kind: str,
    condition: str | None,
    trial: int | None,
    answers: Mapping[str, int | str],
    at: datetime,
) -> None:
    """One ``survey_answers`` row per item of the page the participant submitted."""
    for item, value in answers.items():
        numeric = float(value) if isinstance(value, int | float) else None
        session.add(
            SurveyAnswer(
                participant_id=participant_id,
                position=position,
                page=page,
                kind=kind,
                condition=condition,
                trial=trial,
                item=item,
                value=str(value),
                numeric=numeric,
                at=at,
            )
        )


def add_transition(
    session: Session,
    participant_id: int,
    *,
    from_position: int,
    to_position: int,
    page: str,
    reason: str,
    at: datetime,
) -> None:
    session.add(
        StudyTransition(
            participant_id=participant_id,
            from_position=from_position,
            to_position=to_position,
            page=page,
            reason=reason,
            at=at,
        )
    )


def add_interaction(
    session: Session,
    participant_id: int,
    *,
    position: int,
    page: str,
    kind: str,
    at: datetime,
    tick: int | None = None,
    value: float | None = None,
    width: int | None = None,
    height: int | None = None,
    client_ms: float | None = None,
) -> None:
    """One interaction event of the participant on the page at ``position``."""
    session.add(
        InteractionEvent(
            participant_id=participant_id, position=position, page=page, kind=kind, tick=tick,
            value=value, width=width, height=height, client_ms=client_ms, at=at,
        )
    )  # fmt: skip


def add_visitor_outcome(session: Session, *, study: str, outcome: str, reason: str) -> None:
    """A visitor turned away before consent, counted (``reason`` cut to the column's 64
    characters; nothing of the visitor's is stored)."""
    session.add(VisitorOutcome(study=study, outcome=outcome, reason=reason[:64]))


def insert_study_trial(
    session: Session,
    participant_id: int,
    *,
    trial_id: int,
    phase: str,
    position: int,
    index: int,
    condition: str | None,
    strategy: str | None,
    block: int | None,
    seed: int,
    at: datetime,
) -> None:
    """Trial ``trial_id`` is the participant's ``index``-th of ``phase`` (of ``condition``) on
    the page at ``position``."""
    session.add(
        StudyTrial(
            participant_id=participant_id, trial_id=trial_id, phase=phase, position=position,
            index=index, condition=condition, strategy=strategy, block=block, seed=seed,
            created_at=at,
        )
    )  # fmt: skip


def touch_participant(session: Session, participant_id: int, *, at: datetime) -> None:
    """The participant was last seen (their row last changed) at ``at``."""
    _loaded(session, participant_id).updated_at = at


def _loaded(session: Session, participant_id: int) -> StudyParticipant:
    row = participant(session, participant_id)
    if row is None:
        raise LookupError(f"no participant {participant_id}")
    return row


def set_trust_report(
    session: Session,
    participant_id: int,
    *,
    reported_trust: dict[str, Any] | None,
    grounding: dict[str, Any] | None,
) -> None:
    """The trust the participant reported after practice and what was fitted from it."""
    row = _loaded(session, participant_id)
    row.reported_trust = reported_trust
    row.grounding = grounding


def record_move(
    session: Session,
    participant_id: int,
    *,
    position: int,
    practice_started: int,
    practice_done: int,
    practice_probed: int,
    attention_failures: int,
    excluded: bool,
    at: datetime,
) -> None:
    """The participant's place in the page sequence and their counters after a move at ``at``
    (its transition is :func:`add_transition`)."""
    row = _loaded(session, participant_id)
    row.position = position
    row.practice_started = practice_started
    row.practice_done = practice_done
    row.practice_probed = practice_probed
    row.attention_failures = attention_failures
    row.excluded = excluded
    row.updated_at = at


def finish_participant(
    session: Session, participant_id: int, status: ParticipantStatus, *, at: datetime
) -> None:
    """The participant's status moves to ``status`` (checked: an illegal move is an
    ``IllegalTransition`` and changes nothing), completed at ``at``."""
    row = _loaded(session, participant_id)
    row.move_to(status)
    row.completed_at = at


def set_outcome(
    session: Session, participant_id: int, *, outcome: str, outcome_code: str | None
) -> None:
    """The participant's outcome and the code shown for it."""
    row = _loaded(session, participant_id)
    row.outcome = outcome
    row.outcome_code = outcome_code


def drop_participant(
    session: Session,
    participant_id: int,
    *,
    outcome: str,
    outcome_code: str | None,
    at: datetime,
) -> None:
    """The participant is dropped at ``at`` with ``outcome`` (checked as
    :func:`finish_participant`)."""
    row = _loaded(session, participant_id)
    row.move_to(ParticipantStatus.DROPPED)
    row.outcome = outcome
    row.outcome_code = outcome_code
    row.completed_at = at
    row.updated_at = at


def exclude_participant(session: Session, participant_id: int, *, at: datetime) -> None:
    """The participant is excluded at ``at`` (checked first: an illegal move is an
    ``IllegalTransition`` and changes nothing); their data stay."""
    row = _loaded(session, participant_id)
    row.move_to(ParticipantStatus.EXCLUDED)
    row.excluded = True
    row.updated_at = at


def mark_withdrawn(
    session: Session, participant_id: int, *, outcome_code: str | None, at: datetime
) -> None:
    """The participant withdrew at ``at`` (checked first: an illegal move changes nothing),
    with outcome ``withdrawn`` (completed then unless they had completed before)."""
    row = _loaded(session, participant_id)
    row.move_to(ParticipantStatus.WITHDRAWN)
    row.updated_at = at
    row.completed_at = row.completed_at or at
    row.outcome = "withdrawn"
    row.outcome_code = outcome_code


def forget_identifiers(session: Session, participant_id: int) -> None:
    """The participant's entry parameters, recruitment id, reported trust and grounding
    erased (their data deleted at withdrawal)."""
    row = _loaded(session, participant_id)
    row.params = {}
    row.prolific_pid = None
    row.reported_trust = None
    row.grounding = None


def study_trial_at(
    session: Session, participant_id: int, *, position: int, index: int
) -> StudyTrial | None:
    """The trial slot ``index`` of the page at ``position`` (None before its first visit)."""
    return session.scalar(
        select(StudyTrial).where(
            StudyTrial.participant_id == participant_id,
            StudyTrial.position == position,
            StudyTrial.index == index,
        )
    )


def condition_trial(
    session: Session, participant_id: int, *, condition: str, index: int
) -> StudyTrial | None:
    """The participant's ``index``-th trial of ``condition``."""
    return session.scalar(
        select(StudyTrial).where(
            StudyTrial.participant_id == participant_id,
            StudyTrial.condition == condition,
            StudyTrial.index == index,
        )
    )


def study_trials(
    session: Session, participant_id: int, *, phase: str | None = None
) -> Sequence[StudyTrial]:
    """The participant's trials (of one phase), in the order they were created."""
    query = select(StudyTrial).where(StudyTrial.participant_id == participant_id)
    if phase is not None:
        query = query.where(StudyTrial.phase == phase).order_by(StudyTrial.index)
    else:
        query = query.order_by(StudyTrial.id)
    return session.scalars(query).all()


def trials_in_phase(
    session: Session, participant_ids: Iterable[int], *, phase: str
) -> Sequence[StudyTrial]:
    """The study trials of ``phase`` the participants of ``participant_ids`` played."""
    return session.scalars(
        select(StudyTrial).where(
            StudyTrial.participant_id.in_(list(participant_ids)), StudyTrial.phase == phase
        )
    ).all()


def study_trial_for(session: Session, trial_id: int) -> StudyTrial | None:
    """The study trial that trial ``trial_id`` itself was played for (no replacement followed)."""
    return session.scalar(select(StudyTrial).where(StudyTrial.trial_id == trial_id))


def study_trial_of(session: Session, trial_id: int) -> StudyTrial | None:
    """The study trial of a trial, or of the trial it replaced (a replacement after a restart
    is played for the study trial of the first)."""
    seen = 0
    tid: int | None = trial_id
    while tid is not None and seen < 100:
        st = study_trial_for(session, tid)
        if st is not None:
            return st
        trial = session.get(Trial, tid)
        tid = trial.replaces_id if trial is not None else None
        seen += 1
    return None


def newest_trial_id(session: Session, participant_id: int) -> int | None:
    """The trial of the participant's newest study trial (as created, not followed)."""
    return session.scalar(
        select(StudyTrial.trial_id)
        .where(StudyTrial.participant_id == participant_id)
        .order_by(StudyTrial.id.desc())
        .limit(1)
    )


def transitions(session: Session, participant_id: int) -> Sequence[StudyTransition]:
    """The participant's moves between pages, in time order."""
    return session.scalars(
        select(StudyTransition)
        .where(StudyTransition.participant_id == participant_id)
        .order_by(StudyTransition.at, StudyTransition.id)
    ).all()


def answers(session: Session, participant_id: int) -> Sequence[SurveyAnswer]:
    """Every answer of the participant, in page order."""
    return session.scalars(
        select(SurveyAnswer)
        .where(SurveyAnswer.participant_id == participant_id)
        .order_by(SurveyAnswer.position, SurveyAnswer.id)
    ).all()


def trial_ids_of(session: Session, participant_id: int) -> list[int]:
    """The ids of the participant's trials (practice and main)."""
    return list(
        session.scalars(
            select(StudyTrial.trial_id).where(StudyTrial.participant_id == participant_id)
        )
    )


def erase_answers_and_logs(
    session: Session, participant_id: int, trial_ids: Sequence[int], session_id: int | None
) -> None:
    """Delete the participant's answers and the logs of ``trial_ids`` (:data:`TRIAL_LOGS`), and
    the recruitment id and data of their visit ``session_id``."""
    session.execute(delete(SurveyAnswer).where(SurveyAnswer.participant_id == participant_id))
    for table in TRIAL_LOGS:
        if trial_ids:
            session.execute(delete(table).where(table.trial_id.in_(list(trial_ids))))
    if session_id is not None:
        session.execute(
            update(ParticipantSession)
            .where(ParticipantSession.id == session_id)
            .values(external_id=None, data={})
        )


def answers_of(
    session: Session, participant_id: int, *, kind: str, items: Iterable[str]
) -> list[AnswerValue]:
    """The trial, item and numeric value of the participant's answers to ``items`` on pages of
    ``kind``."""
    rows = session.execute(
        select(SurveyAnswer.trial, SurveyAnswer.item, SurveyAnswer.numeric).where(
            SurveyAnswer.participant_id == participant_id,
            SurveyAnswer.kind == kind,
            SurveyAnswer.item.in_(tuple(items)),
        )
    )
    return [AnswerValue(trial, item, numeric) for trial, item, numeric in rows]


def answers_after_trial(
    session: Session, participant_id: int, *, kind: str, condition: str, trial: int
) -> dict[str, float]:
    """item -> numeric of the participant's answers on the `kind` page after a condition's trial."""
    rows = session.execute(
        select(SurveyAnswer.item, SurveyAnswer.numeric).where(
            SurveyAnswer.participant_id == participant_id,
            SurveyAnswer.kind == kind,
            SurveyAnswer.condition == condition,
            SurveyAnswer.trial == trial,
        )
    )
    return {item: float(numeric) for item, numeric in rows if numeric is not None}


__all__ = [
    "TRIAL_LOGS",
    "AnswerValue",
    "active_participants",
    "add_answers",
    "add_interaction",
    "add_transition",
    "add_visitor_outcome",
    "answers",
    "answers_after_trial",
    "answers_of",
    "condition_trial",
    "drop_participant",
    "entries_since",
    "erase_answers_and_logs",
    "exclude_participant",
    "finish_participant",
    "forget_identifiers",
    "insert_participant",
    "insert_study_trial",
    "label_counts",
    "last_transition_reason",
    "live_trial_count",
    "mark_withdrawn",
    "newest_trial_id",
    "order_counts",
    "participant",
    "participant_anywhere",
    "participant_by_code",
    "participant_by_pid",
    "record_move",
    "set_outcome",
    "set_trust_report",
    "studies_with_pid",
    "study_of_code",
    "study_of_participant",
    "study_trial_at",
    "study_trial_for",
    "study_trial_of",
    "study_trials",
    "touch_participant",
    "transitions",
    "trial_ids_of",
    "trials_in_phase",
]
