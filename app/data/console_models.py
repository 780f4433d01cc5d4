"""The experimenter console's tables: accounts, their login sessions, and the actions log.

Passwords are stored only as argon2 hashes (`app.console.accounts`); a login session is stored
only as the SHA-256 of its random token, so the table cannot be replayed as cookies. Every
action an experimenter takes on a study or participant (exclude, end a trial, close a study...)
is one `console_actions` row with who, when, what and why.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
    true,
)
from sqlalchemy.orm import Mapped, mapped_column

from app.data.base import Base, utcnow
from app.data.state_machine import StateMachine


class Experimenter(Base):
    __tablename__ = "experimenters"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    email: Mapped[str] = mapped_column(String(254), unique=True)  # stored lower-case
    password_hash: Mapped[str] = mapped_column(String(255))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    last_login_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    #: manages accounts and sees every study (accounts from before roles are admins)
    is_admin: Mapped[bool] = mapped_column(Boolean, default=False, server_default=true())


class ExperimenterSession(Base):
    """One login: valid until logged out, idle too long, or older than the absolute limit."""

    __tablename__ = "experimenter_sessions"
    __table_args__ = (Index("ix_experimenter_sessions_experimenter", "experimenter_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)  # sha256 hex of the token
    experimenter_id: Mapped[int] = mapped_column(ForeignKey("experimenters.id", ondelete="CASCADE"))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    last_seen_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    ended_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    client: Mapped[str | None] = mapped_column(String(64), nullable=True)  # address at login


class ConsoleAction(Base):
    """An experimenter's action: who (email kept, so the log survives an account's removal),
    when, what on which target, and why."""

    __tablename__ = "console_actions"
    __table_args__ = (Index("ix_console_actions_target", "target_kind", "target"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    experimenter: Mapped[str] = mapped_column(String(254))  # email
    action: Mapped[str] = mapped_column(String(40))
    target_kind: Mapped[str] = mapped_column(String(20))  # study | participant | trial | account
    target: Mapped[str] = mapped_column(String(64))
    study: Mapped[str | None] = mapped_column(String(64), nullable=True)
    reason: Mapped[str] = mapped_column(Text, default="")
    data: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)


class LoginThrottle(Base):
    """Login attempts per key (an address, an account and address, an account from unknown
    browsers) in the current and the previous period: every worker counts here, before it
    verifies a password, and the counts survive a restart (``app.console.throttle``)."""

    __tablename__ = "login_throttle"

    key: Mapped[str] = mapped_column(String(400), primary_key=True)
    period: Mapped[int] = mapped_column(Integer)  # seconds since the epoch // period length
    attempts: Mapped[int] = mapped_column(Integer)  # attempts in `period`
    previous_attempts: Mapped[int] = mapped_column(Integer, default=0)  # in `period - 1`


class StudyStatus:
    OPEN = "open"  # recruiting
    PAUSED = "paused"  # new arrivals see "not recruiting"; those inside go on
    CLOSED = "closed"  # for good: no new arrivals; those inside may finish


STUDY_STATUSES = (StudyStatus.OPEN, StudyStatus.PAUSED, StudyStatus.CLOSED)
#: a study opens and pauses at will; closing is for good
STUDY_MACHINE = StateMachine(
    "study",
    {
        StudyStatus.OPEN: frozenset({StudyStatus.PAUSED, StudyStatus.CLOSED}),
        StudyStatus.PAUSED: frozenset({StudyStatus.OPEN, StudyStatus.CLOSED}),
        StudyStatus.CLOSED: frozenset(),
    },
)


class Study(Base):
    """A study: a protocol stored as it was when the study was created, its own participant
    link (``/study/{slug}``) and counterbalancing (participants with ``study`` = its name)."""

    __tablename__ = "studies"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    slug: Mapped[str] = mapped_column(String(64), unique=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)  # = study_participants.study
    protocol_text: Mapped[str] = mapped_column(Text)  # the YAML as uploaded or read
    protocol_source: Mapped[str] = mapped_column(String(255))  # file name it came from
    status: Mapped[str] = mapped_column(String(16), default=StudyStatus.OPEN)
    target_completers: Mapped[int | None] = mapped_column(Integer, nullable=True)
    is_default: Mapped[bool] = mapped_column(Boolean, default=False)  # the one at /study
    created_by: Mapped[str | None] = mapped_column(String(254), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class StudyMember(Base):
    """An account's role in a study: owner, collaborator or viewer (``app.console.roles``)."""

    __tablename__ = "study_members"
    __table_args__ = (UniqueConstraint("study_id", "experimenter_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"))
    experimenter_id: Mapped[int] = mapped_column(
        ForeignKey("experimenters.id", ondelete="CASCADE"), index=True
    )
    role: Mapped[str] = mapped_column(String(16))
    granted_by: Mapped[str | None] = mapped_column(String(254), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class PasswordReset(Base):
    """A one-time link to set an account's password: only the SHA-256 of its token is kept."""

    __tablename__ = "password_resets"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    experimenter_id: Mapped[int] = mapped_column(
        ForeignKey("experimenters.id", ondelete="CASCADE"), index=True
    )
    created_by: Mapped[str] = mapped_column(String(254))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    expires_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    used_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


__all__ = [
    "STUDY_MACHINE",
    "STUDY_STATUSES",
    "ConsoleAction",
    "Experimenter",
    "ExperimenterSession",
    "LoginThrottle",
    "PasswordReset",
    "Study",
    "StudyMember",
    "StudyStatus",
]
