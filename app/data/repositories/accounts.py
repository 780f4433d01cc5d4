"""Queries on the console's experimenter accounts, their login sessions, password reset links
and study roles (the rules — hashing, who may do what — are in ``app.console``)."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime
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


def insert_experimenter(
    session: Session, *, email: str, password_hash: str, is_admin: bool, at: datetime
) -> Experimenter:
    """A new account created at ``at``, flushed (it has its id)."""
    row = Experimenter(email=email, password_hash=password_hash, created_at=at, is_admin=is_admin)
    session.add(row)
    session.flush()
    return row


def _loaded(session: Session, experimenter_id: int) -> Experimenter:
    row = session.get(Experimenter, experimenter_id)
    if row is None:
        raise LookupError(f"no account {experimenter_id}")
    return row


def set_password_hash(session: Session, experimenter_id: int, password_hash: str) -> None:
    _loaded(session, experimenter_id).password_hash = password_hash


def record_login(session: Session, experimenter_id: int, *, at: datetime) -> None:
    """The account logged in at ``at``."""
    _loaded(session, experimenter_id).last_login_at = at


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


def insert_reset(
    session: Session,
    *,
    token_hash: str,
    experimenter_id: int,
    created_by: str,
    at: datetime,
    expires_at: datetime,
) -> None:
    session.add(
        PasswordReset(
            token_hash=token_hash,
            experimenter_id=experimenter_id,
            created_by=created_by,
            created_at=at,
            expires_at=expires_at,
        )
    )


def spend_unused_resets(session: Session, experimenter_id: int, *, at: datetime) -> None:
    """The account's unused reset links are used up at ``at`` (they stop working)."""
    for row in unused_resets(session, experimenter_id):
        row.used_at = at


def spend_reset(session: Session, token_hash: str, *, at: datetime) -> None:
    """The reset link of ``token_hash`` is used at ``at``; LookupError if there is none."""
    row = reset_by_hash(session, token_hash)
    if row is None:
        raise LookupError("no such reset link")
    row.used_at = at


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


def insert_login_session(
    session: Session, *, token_hash: str, experimenter_id: int, client: str | None, at: datetime
) -> None:
    """A new login session started (and last used) at ``at``."""
    session.add(
        ExperimenterSession(
            token_hash=token_hash,
            experimenter_id=experimenter_id,
            created_at=at,
            last_seen_at=at,
            client=client,
        )
    )


def touch_login_session(session: Session, session_id: int, *, at: datetime) -> None:
    """The login session, if it has not ended, was last used at ``at``."""
    row = login_session(session, session_id)
    if row is not None and row.ended_at is None:
        row.last_seen_at = at


def end_login_session(session: Session, token_hash: str, *, at: datetime) -> None:
    """The login session of ``token_hash``, if it has not ended, ends at ``at``."""
    row = login_session_by_hash(session, token_hash)
    if row is not None and row.ended_at is None:
        row.ended_at = at


def end_login_sessions(session: Session, experimenter_id: int, *, at: datetime) -> None:
    """Every login session of the account that has not ended ends at ``at``."""
    for row in open_login_sessions(session, experimenter_id):
        row.ended_at = at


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


def insert_membership(
    session: Session, *, study_id: int, experimenter_id: int, role: str, granted_by: str
) -> None:
    """A new role of the account in the study, flushed."""
    session.add(
        StudyMember(
            study_id=study_id, experimenter_id=experimenter_id, role=role, granted_by=granted_by
        )
    )
    session.flush()


def set_membership_role(
    session: Session, membership_id: int, *, role: str, granted_by: str
) -> None:
    """The role of study role row ``membership_id`` changed by ``granted_by``, flushed."""
    row = session.get(StudyMember, membership_id)
    if row is None:
        raise LookupError(f"no study role {membership_id}")
    row.role, row.granted_by = role, granted_by
    session.flush()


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
    "end_login_session",
    "end_login_sessions",
    "experimenter",
    "experimenter_by_email",
    "experimenters",
    "insert_experimenter",
    "insert_login_session",
    "insert_membership",
    "insert_reset",
    "login_session",
    "login_session_by_hash",
    "members",
    "membership",
    "open_login_sessions",
    "other_owner",
    "record_login",
    "reset_by_hash",
    "role_in",
    "roles_of",
    "set_membership_role",
    "set_password_hash",
    "spend_reset",
    "spend_unused_resets",
    "touch_login_session",
    "unused_resets",
]
