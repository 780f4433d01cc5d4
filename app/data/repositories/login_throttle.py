"""Queries on the login attempt counts (``login_throttle``: a count per key and one-minute
period, and the count of the period before); the limits are applied in
``app.console.throttle``.

The count is one upsert (``INSERT … ON CONFLICT DO UPDATE … RETURNING``, SQLite ≥ 3.35 and
PostgreSQL), atomic under concurrency on both."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple, cast

from sqlalchemy import CursorResult, Executable, case, delete, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from app.data.base import table_of
from app.data.console_models import LoginThrottle

_table = table_of(LoginThrottle)


class AttemptCounts(NamedTuple):
    """A key's attempts in the current period (this one included) and in the one before."""

    attempts: int
    previous: int


def _upsert(session: Session, key: str, period: int) -> Executable:
    dialect = session.get_bind().dialect.name
    insert = postgresql.insert if dialect == "postgresql" else sqlite.insert
    c = _table.c
    stmt = insert(_table).values(key=key, period=period, attempts=1, previous_attempts=0)
    return stmt.on_conflict_do_update(
        index_elements=[c.key],
        set_={
            # every expression reads the row as it was before this update
            "previous_attempts": case(
                (c.period == period, c.previous_attempts),
                (c.period == period - 1, c.attempts),
                else_=0,
            ),
            "attempts": case((c.period == period, c.attempts + 1), else_=1),
            "period": period,
        },
    ).returning(c.attempts, c.previous_attempts)


def count_attempt(session: Session, key: str, period: int) -> AttemptCounts:
    """Count one attempt under ``key`` in ``period`` (minutes since the epoch)."""
    attempts, previous = session.execute(_upsert(session, key, period)).one()
    return AttemptCounts(int(attempts), int(previous))


def uncount_attempt(session: Session, key: str) -> None:
    """Take back one attempt counted under ``key`` in its current period."""
    session.execute(
        update(_table).where(_table.c.key == key).values(attempts=_table.c.attempts - 1)
    )


def delete_keys(session: Session, keys: Sequence[str]) -> None:
    session.execute(delete(_table).where(_table.c.key.in_(list(keys))))


def delete_before(session: Session, period: int) -> int:
    """Delete the keys last counted before ``period``; how many."""
    done = cast(CursorResult[Any], session.execute(delete(_table).where(_table.c.period < period)))
    return done.rowcount or 0


__all__ = ["AttemptCounts", "count_attempt", "delete_before", "delete_keys", "uncount_attempt"]
