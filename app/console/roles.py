"""Who may do what in which study: an account's role per study, and what each role may do.

- an **admin** (``experimenters.is_admin``) manages accounts and may do everything in every
  study, and is the only one to see trials that belong to no study (the demo) and the server's
  metrics;
- a study's **owner** (whoever created it, and whom an owner or admin makes one) may do
  everything in it: watch, exclude, end trials, export, read reports, open, pause or close it,
  set its target, and give or take roles in it;
- a **collaborator** may watch, exclude participants, end trials, export and read reports;
- a **viewer** may watch (the monitor, games live and replayed, participants' pages) and read
  reports, and sees no identifiers (no crowdsourcing ids);
- any other account does not see the study at all.

Every console route asks for one of the abilities below (``tests/console/test_route_guard.py``
holds the table and calls every route as every role).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import orjson
from sqlalchemy.orm import Session

from app.console.accounts import AccountError, account_by_email
from app.data.repositories import accounts as repo

OWNER, COLLABORATOR, VIEWER = "owner", "collaborator", "viewer"
ROLES = (OWNER, COLLABORATOR, VIEWER)
ADMIN = "admin"

#: what each ability needs at least
WATCH, ACT, MANAGE = "watch", "act", "manage"
_NEEDS = {WATCH: VIEWER, ACT: COLLABORATOR, MANAGE: OWNER}
_RANK = {VIEWER: 1, COLLABORATOR: 2, OWNER: 3, ADMIN: 4}


def allows(role: str | None, ability: str) -> bool:
    """Whether ``role`` (a study role, ``admin``, or None for none) has ``ability``."""
    if role is None:
        return False
    return _RANK[role] >= _RANK[_NEEDS[ability]]


def sees_identifiers(role: str | None) -> bool:
    """Viewers see no crowdsourcing ids."""
    return role is not None and _RANK[role] >= _RANK[COLLABORATOR]


#: the fields that identify a participant outside the study (what a viewer is not shown)
IDENTIFIERS = frozenset({"prolific_pid", "external_id"})


def without_identifiers(value: Any) -> Any:
    """``value`` (JSON-like) with every :data:`IDENTIFIERS` field set to None."""
    if isinstance(value, dict):
        return {k: (None if k in IDENTIFIERS else without_identifiers(v)) for k, v in value.items()}
    if isinstance(value, list):
        return [without_identifiers(v) for v in value]
    return value


def strip_identifiers(text: bytes) -> bytes:
    """A JSON document with :func:`without_identifiers` applied."""
    return orjson.dumps(without_identifiers(orjson.loads(text)))


class RoleError(ValueError):
    """A bad role, an unknown account, or the last owner of a study taken away."""


@dataclass(frozen=True, slots=True)
class Member:
    email: str
    role: str
    granted_by: str | None


def role_in(s: Session, experimenter_id: int, study_id: int) -> str | None:
    """The account's role in the study (None: none; admins are not asked here)."""
    return repo.role_in(s, experimenter_id, study_id)


def roles_of(s: Session, experimenter_id: int) -> dict[int, str]:
    """Study id -> the account's role there."""
    return repo.roles_of(s, experimenter_id)


def members(s: Session, study_id: int) -> list[Member]:
    return [Member(m.email, m.role, m.granted_by) for m in repo.members(s, study_id)]


def grant(s: Session, *, study_id: int, email: str, role: str, by: str) -> Member:
    """Give ``email`` the ``role`` in the study (replacing the one it had)."""
    if role not in ROLES:
        raise RoleError(f"no role {role!r}; roles are {', '.join(ROLES)}")
    try:
        account = account_by_email(s, email)
    except AccountError as exc:
        raise RoleError(str(exc)) from None
    row = repo.membership(s, study_id, account.id)
    if row is not None and row.role == OWNER and role != OWNER:
        _keep_an_owner(s, study_id, account.id)
    if row is None:
        repo.insert_membership(
            s, study_id=study_id, experimenter_id=account.id, role=role, granted_by=by
        )
    else:
        repo.set_membership_role(s, row.id, role=role, granted_by=by)
    return Member(account.email, role, by)


def revoke(s: Session, *, study_id: int, email: str) -> str:
    """Take ``email``'s role in the study away; the role it had."""
    try:
        account = account_by_email(s, email)
    except AccountError as exc:
        raise RoleError(str(exc)) from None
    role = role_in(s, account.id, study_id)
    if role is None:
        raise RoleError(f"{account.email} has no role in this study")
    if role == OWNER:
        _keep_an_owner(s, study_id, account.id)
    repo.delete_membership(s, study_id, account.id)
    return role


def _keep_an_owner(s: Session, study_id: int, leaving: int) -> None:
    if repo.other_owner(s, study_id, OWNER, leaving) is None:
        raise RoleError("a study keeps at least one owner: make another owner first")


__all__ = [
    "ACT",
    "ADMIN",
    "COLLABORATOR",
    "IDENTIFIERS",
    "MANAGE",
    "OWNER",
    "ROLES",
    "VIEWER",
    "WATCH",
    "Member",
    "RoleError",
    "allows",
    "grant",
    "members",
    "revoke",
    "role_in",
    "roles_of",
    "sees_identifiers",
    "strip_identifiers",
    "without_identifiers",
]
