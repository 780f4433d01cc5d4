"""Queries of the export (``app.data.export``): what a scope covers and the per-participant
tables, as named records; the per-trial logs are streamed by :mod:`.export_logs`.

Every function reads through the session of the export's one read transaction
(:func:`snapshot`). Functions given the ids of the scope read only those rows: in SQL (``IN``)
when there are few (:data:`NARROW`, the JSON bundle's one participant), else by reading the
table and keeping the scope's rows.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Collection, Iterator, Sequence
from contextlib import contextmanager
from datetime import datetime
from typing import Any, NamedTuple

from sqlalchemy import Engine, func, inspect, select, text
from sqlalchemy.orm import Session

from app.data.console_models import ConsoleAction, Study
from app.data.models import (
    AutonomyChange,
    GameEventRow,
    OutcomeRow,
    RelationalEventRow,
    Trial,
    TrialInput,
    TrustWindow,
)
from app.data.study_models import (
    InteractionEvent,
    StudyParticipant,
    StudyTransition,
    StudyTrial,
    SurveyAnswer,
    VisitorOutcome,
)
from app.data.synthetic_models import LatentTrustRow

#: a scope this small is selected in SQL (``IN``); a larger one by reading the table and filtering
NARROW = 500

#: the per-trial log tables, by the name of their exported file
LOG_TABLES: dict[str, Any] = {
    "events": RelationalEventRow,
    "inputs": TrialInput,
    "game_events": GameEventRow,
    "windows": TrustWindow,
    "latent_trust": LatentTrustRow,
    "autonomy": AutonomyChange,
}


@contextmanager
def snapshot(engine: Engine) -> Iterator[Session]:
    """A session reading one consistent snapshot of the database (never writing): SQLite
    ``BEGIN`` and a first read fix the WAL snapshot; PostgreSQL ``REPEATABLE READ, READ ONLY``."""
    if engine.dialect.name == "sqlite":
        conn = engine.connect().execution_options(isolation_level="AUTOCOMMIT")
        try:
            conn.exec_driver_sql("BEGIN")
            conn.exec_driver_sql("SELECT count(*) FROM sqlite_master").all()  # fixes the snapshot
            with Session(bind=conn) as s:
                yield s
        finally:
            conn.exec_driver_sql("ROLLBACK")
            conn.close()
        return
    conn = engine.connect().execution_options(isolation_level="REPEATABLE READ")
    try:
        with conn.begin():
            if engine.dialect.name == "postgresql":
                conn.execute(text("SET TRANSACTION READ ONLY"))
            with Session(bind=conn) as s:
                yield s
    finally:
        conn.close()


def _narrow(query: Any, column: Any, ids: Collection[int]) -> Any:
    return query.where(column.in_(sorted(ids))) if len(ids) <= NARROW else query


# -- the scope ---------------------------------------------------------------------------------
class StudyCount(NamedTuple):
    study: str
    participants: int


class ScopeParticipant(NamedTuple):
    id: int
    code: str
    study: str
    assignment: dict[str, Any] | None


class StudyTrialRecord(NamedTuple):
    id: int
    participant_id: int
    trial_id: int
    phase: str
    condition: str | None
    strategy: str | None
    block: int | None
    slot: int  # the study trial's index in its phase or condition
    seed: int


def studies_in(session: Session) -> list[StudyCount]:
    """Every study in the database with its number of participants, by name."""
    return [
        StudyCount(str(name), int(n))
        for name, n in session.execute(
            select(StudyParticipant.study, func.count())
            .group_by(StudyParticipant.study)
            .order_by(StudyParticipant.study)
        )
    ]


def scope_participants(session: Session, study: str | None) -> list[ScopeParticipant]:
    """The participants of ``study`` (None: of every study), in no particular order."""
    q = select(
        StudyParticipant.id,
        StudyParticipant.code,
        StudyParticipant.study,
        StudyParticipant.assignment,
    )
    if study is not None:
        q = q.where(StudyParticipant.study == study)
    return [ScopeParticipant(int(i), str(c), str(st), a) for i, c, st, a in session.execute(q)]


def replacements(session: Session) -> dict[int, int]:
    """Trial id -> the trial that replaced it."""
    return {
        int(a): int(b)
        for a, b in session.execute(
            select(Trial.id, Trial.replaced_by_id).where(Trial.replaced_by_id.is_not(None))
        )
        if b is not None
    }


def study_trials(session: Session) -> list[StudyTrialRecord]:
    """Every study trial, in the order created."""
    return [
        StudyTrialRecord(
            int(r.id),
            int(r.participant_id),
            int(r.trial_id),
            str(r.phase),
            r.condition,
            r.strategy,
            r.block,
            int(r.slot),
            int(r.seed),
        )
        for r in session.execute(
            select(
                StudyTrial.id,
                StudyTrial.participant_id,
                StudyTrial.trial_id,
                StudyTrial.phase,
                StudyTrial.condition,
                StudyTrial.strategy,
                StudyTrial.block,
                StudyTrial.index.label("slot"),  # not "index": a row's own method
                StudyTrial.seed,
            ).order_by(StudyTrial.id)
        )
    ]


def log_counts(session: Session) -> dict[str, Counter[int]]:
    """Per log table (:data:`LOG_TABLES`): trial id -> its rows."""
    return {
        name: Counter(
            {
                int(t): int(n)
                for t, n in session.execute(
                    select(model.trial_id, func.count()).group_by(model.trial_id)
                )
            }
        )
        for name, model in LOG_TABLES.items()
    }


# -- the state of the studies ------------------------------------------------------------------
class IdStatus(NamedTuple):
    id: int
    status: str


class NameStatus(NamedTuple):
    name: str
    status: str


def participant_statuses(session: Session) -> list[IdStatus]:
    return [
        IdStatus(int(i), str(st))
        for i, st in session.execute(select(StudyParticipant.id, StudyParticipant.status))
    ]


def trials_in_status(session: Session, statuses: Collection[str]) -> list[IdStatus]:
    return [
        IdStatus(int(i), str(st))
        for i, st in session.execute(
            select(Trial.id, Trial.status).where(Trial.status.in_(tuple(statuses)))
        )
    ]


def _has_studies(session: Session) -> bool:
    return bool(inspect(session.connection()).has_table("studies"))


def study_statuses(session: Session) -> list[NameStatus]:
    """Every study record's status (none on a database without study records)."""
    if not _has_studies(session):
        return []
    return [
        NameStatus(str(n), str(st)) for n, st in session.execute(select(Study.name, Study.status))
    ]


def stored_protocol(session: Session, name: str) -> str | None:
    """The protocol stored with the study record of ``name``, if any."""
    if not _has_studies(session):
        return None
    return session.scalar(select(Study.protocol_text).where(Study.name == name))


# -- per-participant tables --------------------------------------------------------------------
class ExclusionRecord(NamedTuple):
    """An experimenter's exclusion of a participant, from the console's log."""

    target: str
    experimenter: str
    at: datetime
    reason: str | None


class LastPage(NamedTuple):
    position: int
    page: str


class InteractionRecord(NamedTuple):
    participant_id: int
    position: int
    page: str
    kind: str
    tick: int | None
    value: float | None
    width: int | None
    height: int | None
    client_ms: float | None
    at: datetime


class PageVisitRecord(NamedTuple):
    participant_id: int
    to_position: int
    page: str
    reason: str
    at: datetime


class AnswerRecord(NamedTuple):
    participant_id: int
    position: int
    page: str
    kind: str
    condition: str | None
    trial: int | None
    item: str
    value: str
    numeric: float | None
    at: datetime


class ProbeAnswer(NamedTuple):
    participant_id: int
    kind: str
    condition: str | None
    trial: int | None
    item: str
    numeric: float | None


class WideAnswer(NamedTuple):
    participant_id: int
    kind: str
    condition: str | None
    item: str
    value: str
    numeric: float | None


class ParticipantOrder(NamedTuple):
    id: int
    status: str
    condition_order: list[str]


class OutcomeBrief(NamedTuple):
    trial_id: int
    success: bool
    time: float
    n_commands: int


def participants(session: Session, ids: Collection[int]) -> list[StudyParticipant]:
    """The participants of ``ids``, by code."""
    rows = [
        r
        for r in session.scalars(_narrow(select(StudyParticipant), StudyParticipant.id, ids))
        if r.id in ids
    ]
    rows.sort(key=lambda r: r.code)
    return rows


def last_pages(session: Session, ids: Collection[int]) -> dict[int, LastPage]:
    """Participant id -> the position and page of their last move."""
    return {
        int(pid): LastPage(int(pos), str(page))
        for pid, pos, page in session.execute(
            _narrow(
                select(
                    StudyTransition.participant_id,
                    StudyTransition.to_position,
                    StudyTransition.page,
                ),
                StudyTransition.participant_id,
                ids,
            ).order_by(StudyTransition.id)
        )
    }


def exclusions(session: Session) -> list[ExclusionRecord]:
    """Every 'participant excluded' action of the console, in the order taken."""
    q = (
        select(ConsoleAction.target, ConsoleAction.experimenter, ConsoleAction.at,
               ConsoleAction.reason)
        .where(ConsoleAction.target_kind == "participant",
               ConsoleAction.action == "participant excluded")
        .order_by(ConsoleAction.id)
    )  # fmt: skip
    return [ExclusionRecord(*row) for row in session.execute(q)]


def console_actions(session: Session) -> Sequence[ConsoleAction]:
    """The console's log, in the order taken."""
    return session.scalars(select(ConsoleAction).order_by(ConsoleAction.id)).all()


def visitor_outcomes(session: Session, study: str | None) -> Sequence[VisitorOutcome]:
    """The visits turned away before consent (of ``study``), in the order they came."""
    q = select(VisitorOutcome).order_by(VisitorOutcome.id)
    if study is not None:
        q = q.where(VisitorOutcome.study == study)
    return session.scalars(q).all()


def _grouped(
    session: Session, query: Any, column: Any, ids: Collection[int], record: Any
) -> dict[int, list[Any]]:
    grouped: dict[int, list[Any]] = {}
    for row in session.execute(_narrow(query, column, ids)):
        if row[0] in ids:
            grouped.setdefault(int(row[0]), []).append(record._make(row))
    return grouped


def interactions(session: Session, ids: Collection[int]) -> dict[int, list[InteractionRecord]]:
    """Participant id -> their interaction events, in the order logged."""
    e = InteractionEvent
    q = select(
        e.participant_id, e.position, e.page, e.kind, e.tick, e.value, e.width, e.height,
        e.client_ms, e.at,
    ).order_by(e.participant_id, e.id)  # fmt: skip
    return _grouped(session, q, e.participant_id, ids, InteractionRecord)


def page_visits(session: Session, ids: Collection[int]) -> dict[int, list[PageVisitRecord]]:
    """Participant id -> their moves between pages, in the order made."""
    t = StudyTransition
    q = select(t.participant_id, t.to_position, t.page, t.reason, t.at).order_by(
        t.participant_id, t.id
    )
    return _grouped(session, q, t.participant_id, ids, PageVisitRecord)


def answers(session: Session, ids: Collection[int]) -> dict[int, list[AnswerRecord]]:
    """Participant id -> their answers, by page position, trial and item."""
    a = SurveyAnswer
    q = select(
        a.participant_id, a.position, a.page, a.kind, a.condition, a.trial, a.item, a.value,
        a.numeric, a.at,
    ).order_by(a.participant_id, a.position, a.trial, a.item, a.id)  # fmt: skip
    return _grouped(session, q, a.participant_id, ids, AnswerRecord)


def probe_answers(
    session: Session, ids: Collection[int], *, kinds: Collection[str], items: Collection[str]
) -> list[ProbeAnswer]:
    """The participants' answers to ``items`` on pages of ``kinds``."""
    a = SurveyAnswer
    q = _narrow(
        select(a.participant_id, a.kind, a.condition, a.trial, a.item, a.numeric),
        a.participant_id,
        ids,
    ).where(a.kind.in_(tuple(kinds)), a.item.in_(tuple(items)))
    return [ProbeAnswer(*row) for row in session.execute(q) if row[0] in ids]


def wide_answers(
    session: Session, ids: Collection[int], *, kinds: Collection[str]
) -> list[WideAnswer]:
    """The participants' answers on pages of ``kinds``, in no particular order."""
    a = SurveyAnswer
    q = _narrow(
        select(a.participant_id, a.kind, a.condition, a.item, a.value, a.numeric),
        a.participant_id,
        ids,
    ).where(a.kind.in_(tuple(kinds)))
    return [WideAnswer(*row) for row in session.execute(q) if row[0] in ids]


def groundings(session: Session, ids: Collection[int]) -> dict[int, Any]:
    """Participant id -> their grounding (the fitted theta and where it came from)."""
    p = StudyParticipant
    q = _narrow(select(p.id, p.grounding), p.id, ids)
    return {int(pid): g for pid, g in session.execute(q) if pid in ids}


def reported_trust(session: Session, ids: Collection[int]) -> dict[int, dict[str, Any]]:
    """Participant id -> the trust they reported after practice (empty: none)."""
    p = StudyParticipant
    q = _narrow(select(p.id, p.reported_trust), p.id, ids)
    return {int(pid): r or {} for pid, r in session.execute(q) if pid in ids}


def participant_orders(session: Session, ids: Collection[int]) -> list[ParticipantOrder]:
    p = StudyParticipant
    q = _narrow(select(p.id, p.status, p.condition_order), p.id, ids)
    return [ParticipantOrder(int(i), st, order) for i, st, order in session.execute(q) if i in ids]


# -- per-trial tables --------------------------------------------------------------------------
def trials(session: Session, ids: Collection[int]) -> dict[int, Trial]:
    return {r.id: r for r in session.scalars(_narrow(select(Trial), Trial.id, ids)) if r.id in ids}


def outcomes(session: Session, ids: Collection[int]) -> dict[int, OutcomeRow]:
    """Trial id -> its outcome."""
    q = _narrow(select(OutcomeRow), OutcomeRow.trial_id, ids)
    return {r.trial_id: r for r in session.scalars(q) if r.trial_id in ids}


def outcome_briefs(session: Session, ids: Collection[int]) -> dict[int, OutcomeBrief]:
    """Trial id -> its success, time and number of commands."""
    o = OutcomeRow
    q = _narrow(select(o.trial_id, o.success, o.time, o.n_commands), o.trial_id, ids)
    return {
        int(t): OutcomeBrief(int(t), bool(ok), float(time), int(n))
        for t, ok, time, n in session.execute(q)
    }


def trial_statuses(session: Session, ids: Collection[int]) -> dict[int, str]:
    return dict(session.execute(_narrow(select(Trial.id, Trial.status), Trial.id, ids)).all())


def event_types(session: Session, ids: Collection[int]) -> dict[int, Counter[str]]:
    """Trial id -> its relational events per type."""
    e = RelationalEventRow
    q = _narrow(select(e.trial_id, e.type, func.count()), e.trial_id, ids).group_by(
        e.trial_id, e.type
    )
    types: dict[int, Counter[str]] = {}
    for trial_id, kind, n in session.execute(q):
        types.setdefault(int(trial_id), Counter())[str(kind)] = int(n)
    return types
