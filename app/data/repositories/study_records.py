"""Queries on the study records (the ``studies`` table: a protocol, a link, a status) and the
console's log of actions taken on them."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime
from typing import Any, NamedTuple

from sqlalchemy import Connection, func, inspect, or_, select, update
from sqlalchemy.orm import Session

from app.data.console_models import ConsoleAction, Study
from app.data.study_models import StudyParticipant


class ParticipantCount(NamedTuple):
    study: str
    status: str
    n: int


class StoredProtocol(NamedTuple):
    name: str
    text: str
    source: str | None


class StudyKey(NamedTuple):
    """What a study is known by: its name, link slug and id."""

    name: str
    slug: str
    id: int


def stored_protocols(conn: Connection) -> list[StoredProtocol]:
    """Every study record's protocol; none on a database without study records (only these
    columns are read, so an older schema's ``studies`` table serves)."""
    if not inspect(conn).has_table("studies"):
        return []
    return [
        StoredProtocol(str(n), str(t), s)
        for n, t, s in conn.execute(select(Study.name, Study.protocol_text, Study.protocol_source))
    ]


def study_keys(conn: Connection) -> list[StudyKey] | None:
    """Every study record's name, slug and id (None: the database has no study records)."""
    if not inspect(conn).has_table("studies"):
        return None
    return [
        StudyKey(str(n), str(s), int(i))
        for n, s, i in conn.execute(select(Study.name, Study.slug, Study.id))
    ]


def studies(session: Session) -> Sequence[Study]:
    """Every study, oldest first."""
    return session.scalars(select(Study).order_by(Study.created_at, Study.id)).all()


def study(session: Session, study_id: int) -> Study | None:
    return session.get(Study, study_id)


def study_by_name(session: Session, name: str) -> Study | None:
    return session.scalar(select(Study).where(Study.name == name))


def study_by_slug(session: Session, slug: str) -> Study | None:
    return session.scalar(select(Study).where(Study.slug == slug))


def study_by_name_or_slug(session: Session, key: str) -> Study | None:
    return session.scalar(select(Study).where(or_(Study.name == key, Study.slug == key)))


def clear_default(session: Session) -> None:
    """No study is the default one any more (one is made it next)."""
    session.execute(update(Study).values(is_default=False))


def insert_study(
    session: Session,
    *,
    slug: str,
    name: str,
    protocol_text: str,
    protocol_source: str,
    status: str,
    created_by: str | None,
    at: datetime,
    target_completers: int | None = None,
    is_default: bool = False,
) -> Study:
    """A new study record created (and last changed) at ``at``, flushed (it has its id)."""
    row = Study(
        slug=slug, name=name, protocol_text=protocol_text, protocol_source=protocol_source,
        status=status, target_completers=target_completers, is_default=is_default,
        created_by=created_by, created_at=at, updated_at=at,
    )  # fmt: skip
    session.add(row)
    session.flush()
    return row


def _loaded(session: Session, study_id: int) -> Study:
    row = session.get(Study, study_id)
    if row is None:
        raise LookupError(f"no study {study_id}")
    return row


def make_default(session: Session, study_id: int) -> None:
    """Study ``study_id`` is the default one (after :func:`clear_default`)."""
    _loaded(session, study_id).is_default = True


def set_study_status(session: Session, study_id: int, status: str, *, at: datetime) -> None:
    """The study's status, changed at ``at`` (the caller checked the transition)."""
    row = _loaded(session, study_id)
    row.status = status
    row.updated_at = at


def set_target_completers(
    session: Session, study_id: int, target: int | None, *, at: datetime
) -> None:
    """The study's target number of completers (None: none), changed at ``at``."""
    row = _loaded(session, study_id)
    row.target_completers = target
    row.updated_at = at


def protocol_text(session: Session, name: str) -> str | None:
    """The protocol YAML stored with the study of ``name``."""
    return session.scalar(select(Study.protocol_text).where(Study.name == name))


def names_with_participants(session: Session) -> Sequence[str]:
    """The study names that have participants (a record or not)."""
    return session.scalars(select(StudyParticipant.study).distinct()).all()


def participant_counts(session: Session, name: str) -> dict[str, int]:
    """The study's participants per status (statuses with none are left out)."""
    return {
        status: int(n)
        for status, n in session.execute(
            select(StudyParticipant.status, func.count())
            .where(StudyParticipant.study == name)
            .group_by(StudyParticipant.status)
        )
    }


def participant_counts_everywhere(session: Session) -> list[ParticipantCount]:
    """Participants per study and status, every study."""
    return [
        ParticipantCount(str(study), str(status), int(n))
        for study, status, n in session.execute(
            select(StudyParticipant.study, StudyParticipant.status, func.count()).group_by(
                StudyParticipant.study, StudyParticipant.status
            )
        )
    ]


def add_console_action(
    session: Session,
    *,
    experimenter: str,
    action: str,
    target_kind: str,
    target: str,
    study: str | None,
    reason: str,
    data: dict[str, Any],
    at: datetime,
) -> None:
    """One entry of the console's log of actions (``target`` cut to the column's 64
    characters)."""
    session.add(
        ConsoleAction(
            at=at, experimenter=experimenter, action=action, target_kind=target_kind,
            target=target[:64], study=study, reason=reason, data=data,
        )
    )  # fmt: skip


def console_actions(
    session: Session, *, study: str | None = None, target: str | None = None, limit: int = 200
) -> Sequence[ConsoleAction]:
    """The console's actions, newest first (of one study, on one target)."""
    query = select(ConsoleAction).order_by(ConsoleAction.at.desc(), ConsoleAction.id.desc())
    if study is not None:
        query = query.where(ConsoleAction.study == study)
    if target is not None:
        query = query.where(ConsoleAction.target == target)
    return session.scalars(query.limit(limit)).all()


__all__ = [
    "ParticipantCount",
    "StoredProtocol",
    "StudyKey",
    "add_console_action",
    "clear_default",
    "console_actions",
    "insert_study",
    "make_default",
    "names_with_participants",
    "participant_counts",
    "participant_counts_everywhere",
    "protocol_text",
    "set_study_status",
    "set_target_completers",
    "stored_protocols",
    "studies",
    "study",
    "study_by_name",
    "study_by_name_or_slug",
    "study_by_slug",
    "study_keys",
]
