"""Experimenter accounts and login sessions (no web code: the routes and the CLI call these).

Passwords are hashed with argon2id and never stored, logged or returned in clear. The
parameters suit a small server (:data:`HASHER`: OWASP's first argon2id configuration, 19 MiB,
2 passes, one lane — about 0.1 s of one core per check), and the login route runs at most a few
checks at once (``login_concurrent_checks``), so a flood of logins costs a bounded amount of
memory and CPU. A hash made with other parameters (argon2-cffi's defaults, 64 MiB, before) still
verifies — argon2 reads them from the hash — and is made again with these on the next login. A login session is a random token given to the
browser once; only its SHA-256 is stored, with the last time it was used, so logout, idle
expiry and account removal take effect on the server and not only in the cookie.
"""

from __future__ import annotations

import functools
import hashlib
import re
import secrets
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy.orm import Session

from app.data.console_models import Experimenter
from app.data.repositories import accounts as repo

MIN_PASSWORD = 10
MAX_PASSWORD = 1024  # argon2 accepts anything; a bound keeps a login request cheap
_EMAIL = re.compile(r"^[^@\s]{1,64}@[^@\s]{1,189}$")

#: argon2id at m = 19 MiB, t = 2, p = 1 (OWASP Password Storage Cheat Sheet): two checks at once
#: take 38 MiB, where argon2-cffi's default (64 MiB, t = 3, p = 4) took 64 MiB each
HASHER = PasswordHasher(time_cost=2, memory_cost=19 * 1024, parallelism=1)
_hasher = HASHER


@functools.cache
def _dummy_hash(hasher: PasswordHasher) -> str:
    """Verified against when the account does not exist, so timing does not tell which emails
    exist (made on first use: an argon2 hash at import would slow every server start); one per
    hasher, so that it costs what a real account's check costs."""
    return hasher.hash(secrets.token_urlsafe(16))


class AccountError(ValueError):
    """A bad email or password, a duplicate or unknown account: the message says which."""


@dataclass(frozen=True, slots=True)
class Account:
    id: int
    email: str
    created_at: datetime
    last_login_at: datetime | None
    is_admin: bool = False


@dataclass(frozen=True, slots=True)
class LoginSession:
    """The experimenter behind a valid session token."""

    session_id: int
    experimenter_id: int
    email: str
    #: manages accounts and may do everything in every study (``app.console.roles``)
    is_admin: bool = False


def _now() -> datetime:
    return datetime.now(UTC)


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def normalise_email(email: str) -> str:
    email = (email or "").strip().lower()
    if not _EMAIL.match(email):
        raise AccountError(f"not an email address: {email!r}")
    return email


def check_password(password: str) -> str:
    if not isinstance(password, str) or len(password) < MIN_PASSWORD:
        raise AccountError(f"the password must have at least {MIN_PASSWORD} characters")
    if len(password) > MAX_PASSWORD:
        raise AccountError(f"the password must have at most {MAX_PASSWORD} characters")
    return password


def hash_password(password: str) -> str:
    return _hasher.hash(check_password(password))


def _account(row: Experimenter) -> Account:
    return Account(row.id, row.email, row.created_at, row.last_login_at, bool(row.is_admin))


# -- accounts ------------------------------------------------------------------------------
def count_accounts(s: Session) -> int:
    return repo.count_experimenters(s)


def add_account(s: Session, *, email: str, password: str, admin: bool = True) -> Account:
    """A new account; an admin unless ``admin`` is false (a member: only the studies it owns
    or was given a role in). The first account and those made from the server's shell are
    admins; the console's admins choose."""
    email = normalise_email(email)
    password_hash = hash_password(password)
    if repo.experimenter_by_email(s, email) is not None:
        raise AccountError(f"an account for {email} exists already")
    row = repo.insert_experimenter(
        s, email=email, password_hash=password_hash, is_admin=bool(admin), at=_now()
    )
    return _account(row)


def list_accounts(s: Session) -> list[Account]:
    return [_account(r) for r in repo.experimenters(s)]


def remove_account(s: Session, *, email: str) -> Account:
    """Remove the account and end its sessions (the actions log keeps its email); its study
    roles and reset links go with it."""
    email = normalise_email(email)
    row = repo.experimenter_by_email(s, email)
    if row is None:
        raise AccountError(f"no account for {email}")
    account = _account(row)
    repo.delete_experimenter(s, row.id)
    return account


def _admins(s: Session) -> int:
    return repo.count_experimenters(s, admins_only=True)


def account_by_email(s: Session, email: str) -> Account:
    row = repo.experimenter_by_email(s, normalise_email(email))
    if row is None:
        raise AccountError(f"no account for {normalise_email(email)}")
    return _account(row)


# -- one-time password reset links ---------------------------------------------------------
RESET_HOURS = 24


def new_reset(s: Session, *, email: str, by: str, hours: float = RESET_HOURS) -> str:
    """A one-time token that sets ``email``'s password within ``hours`` (only its SHA-256 is
    stored; earlier unused links of the account stop working)."""
    account = account_by_email(s, email)
    now = _now()
    repo.spend_unused_resets(s, account.id, at=now)
    token = secrets.token_urlsafe(32)
    repo.insert_reset(
        s,
        token_hash=_digest(token),
        experimenter_id=account.id,
        created_by=by,
        at=now,
        expires_at=now + timedelta(hours=hours),
    )
    return token


def reset_account(s: Session, token: str) -> Account | None:
    """The account a valid, unused, unexpired reset token is for (None: not valid)."""
    row = repo.reset_by_hash(s, _digest(token or ""))
    if row is None or row.used_at is not None or _now() > _aware(row.expires_at):
        return None
    account = repo.experimenter(s, row.experimenter_id)
    return _account(account) if account is not None else None


def use_reset(s: Session, token: str, password: str) -> Account:
    """Set the password of the reset token's account, spend the token and end the account's
    login sessions; AccountError for a bad token or password (nothing changes)."""
    account = reset_account(s, token)
    if account is None:
        raise AccountError("this link is not valid (used, expired or replaced by a newer one)")
    password_hash = hash_password(password)
    repo.set_password_hash(s, account.id, password_hash)
    now = _now()
    repo.spend_reset(s, _digest(token), at=now)
    repo.end_login_sessions(s, account.id, at=now)
    return account


def authenticate(s: Session, *, email: str, password: str) -> Account | None:
    """The account if the password is right, else None (same work either way)."""
    try:
        email = normalise_email(email)
    except AccountError:
        email = ""
    row = repo.experimenter_by_email(s, email) if email else None
    candidate = row.password_hash if row is not None else _dummy_hash(_hasher)
    try:
        ok = isinstance(password, str) and len(password) <= MAX_PASSWORD
        ok = _hasher.verify(candidate, password if ok else "") and ok
    except (VerificationError, InvalidHashError):
        ok = False
    if row is None or not ok:
        return None
    if _hasher.check_needs_rehash(row.password_hash):
        repo.set_password_hash(s, row.id, _hasher.hash(password))
    repo.record_login(s, row.id, at=_now())
    return _account(row)


# -- login sessions ------------------------------------------------------------------------
def _digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def start_session(s: Session, account: Account, *, client: str | None = None) -> str:
    """A new session for `account`; returns its token (give it to the browser, store nothing)."""
    token = secrets.token_urlsafe(32)
    now = _now()
    repo.insert_login_session(
        s,
        token_hash=_digest(token),
        experimenter_id=account.id,
        client=(client or "")[:64] or None,
        at=now,
    )
    return token


def find_session(
    s: Session, token: str, *, idle: timedelta, lifetime: timedelta, now: datetime | None = None
) -> tuple[LoginSession, bool] | None:
    """The session of `token` if valid now, and whether its last use is old enough to record.

    Invalid: unknown, logged out, unused for longer than `idle`, or older than `lifetime`.
    """
    now = now or _now()
    row = repo.login_session_by_hash(s, _digest(token))
    if row is None or row.ended_at is not None:
        return None
    if now - _aware(row.last_seen_at) > idle or now - _aware(row.created_at) > lifetime:
        return None
    account = repo.experimenter(s, row.experimenter_id)
    if account is None:
        return None
    stale = now - _aware(row.last_seen_at) > min(idle / 10, timedelta(minutes=1))
    return LoginSession(row.id, account.id, account.email, bool(account.is_admin)), stale


def touch_session(s: Session, session_id: int) -> None:
    repo.touch_login_session(s, session_id, at=_now())


def end_session(s: Session, token: str) -> None:
    repo.end_login_session(s, _digest(token), at=_now())


__all__ = [
    "HASHER",
    "MIN_PASSWORD",
    "RESET_HOURS",
    "Account",
    "AccountError",
    "LoginSession",
    "account_by_email",
    "add_account",
    "authenticate",
    "count_accounts",
    "end_session",
    "find_session",
    "hash_password",
    "list_accounts",
    "new_reset",
    "normalise_email",
    "remove_account",
    "reset_account",
    "start_session",
    "touch_session",
    "use_reset",
]
