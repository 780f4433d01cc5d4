"""Queries on the console's experimenter accounts, their login sessions, password reset links
and study roles (the rules — hashing, who may do what — are in ``app.console``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.data.console_models import Experimenter, ExperimenterSession, PasswordReset, StudyMember


class MemberRow(NamedTuple):
    """One account's role in a study."""

    email: str
    role: str
    granted_by: str | None


# -- accounts ------------------------------------------------------------------------------
def count_experimenters(session: Session, *, admins_only: bool = False) -> int:
    query = select(func.count()).select_from(Experimenter)
    if admins_only:
        query = query.where(Experimenter.is_admin)
    return int(session.scalar(query) or 0)


def experimenter(session: Session, experimenter_id: int) -> Experimenter | None:
    return session.get(Experimenter, experimenter_id)


def experimenter_by_email(session: Session, email: str) -> Experimenter | None:
    """The account of ``email`` (already normalised), if any."""
    return session.scalar(select(Experimenter).where(Experimenter.email == email))


def experimenters(session: Session) -> Sequence[Experimenter]:
    """Every account, by email."""
    return session.scalars(select(Experimenter).order_by(Experimenter.email)).all()


def delete_experimenter(session: Session, experimenter_id: int) -> None:
    """Delete the account with its login sessions, study roles and reset links."""
    for model in (ExperimenterSession, StudyMember, PasswordReset):
        session.execute(delete(model).where(model.experimenter_id == experimenter_id))
    session.execute(delete(Experimenter).where(Experimenter.id == experimenter_id))


# -- password reset links ------------------------------------------------------------------
def unused_resets(session: Session, experimenter_id: int) -> Sequence[PasswordReset]:
    return session.scalars(
        select(PasswordReset).where(
            PasswordReset.experimenter_id == experimenter_id, PasswordReset.used_at.is_(None)
        )
    ).all()


def reset_by_hash(session: Session, token_hash: str) -> PasswordReset | None:
    return session.scalar(select(PasswordReset).where(PasswordReset.token_hash == token_hash))


# -- login sessions ------------------------------------------------------------------------
def login_session(session: Session, session_id: int) -> ExperimenterSession | None:
    return session.get(ExperimenterSession, session_id)


def login_session_by_hash(session: Session, token_hash: str) -> ExperimenterSession | None:
    return session.scalar(
        select(ExperimenterSession).where(ExperimenterSession.token_hash == token_hash)
    )


def open_login_sessions(session: Session, experimenter_id: int) -> Sequence[ExperimenterSession]:
    """The account's login sessions that have not ended."""
    return session.scalars(
        select(ExperimenterSession).where(
            ExperimenterSession.experimenter_id == experimenter_id,
            ExperimenterSession.ended_at.is_(None),
        )
    ).all()


# -- study roles ---------------------------------------------------------------------------
def role_in(session: Session, experimenter_id: int, study_id: int) -> str | None:
    return session.scalar(
        select(StudyMember.role).where(
            StudyMember.study_id == study_id, StudyMember.experimenter_id == experimenter_id
        )
    )


def roles_of(session: Session, experimenter_id: int) -> dict[int, str]:
    """Study id -> the account's role there."""
    return {
        study_id: role
        for study_id, role in session.execute(
            select(StudyMember.study_id, StudyMember.role).where(
                StudyMember.experimenter_id == experimenter_id
            )
        )
    }


def members(session: Session, study_id: int) -> list[MemberRow]:
    """The study's accounts with their roles, by email."""
    return [
        MemberRow(*row)
        for row in session.execute(
            select(Experimenter.email, StudyMember.role, StudyMember.granted_by)
            .join(Experimenter, Experimenter.id == StudyMember.experimenter_id)
            .where(StudyMember.study_id == study_id)
            .order_by(Experimenter.email)
        )
    ]


def membership(session: Session, study_id: int, experimenter_id: int) -> StudyMember | None:
    return session.scalar(
        select(StudyMember).where(
            StudyMember.study_id == study_id, StudyMember.experimenter_id == experimenter_id
        )
    )


def delete_membership(session: Session, study_id: int, experimenter_id: int) -> None:
    session.execute(
        delete(StudyMember).where(
            StudyMember.study_id == study_id, StudyMember.experimenter_id == experimenter_id
        )
    )


def other_owner(session: Session, study_id: int, owner_role: str, leaving: int) -> int | None:
    """An account other than ``leaving`` with role ``owner_role`` in the study, if any."""
    return session.scalars(
        select(StudyMember.experimenter_id).where(
            StudyMember.study_id == study_id,
            StudyMember.role == owner_role,
            StudyMember.experimenter_id != leaving,
        )
    ).first()


__all__ = [
    "MemberRow",
    "count_experimenters",
    "delete_experimenter",
    "delete_membership",
    "experimenter",
    "experimenter_by_email",
    "experimenters",
    "login_session",
    "login_session_by_hash",
    "members",
    "membership",
    "open_login_sessions",
    "other_owner",
    "reset_by_hash",
    "role_in",
    "roles_of",
    "unused_resets",
]
