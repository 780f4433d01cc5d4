"""Queries of shared hosting (:mod:`app.live.hosting.leases` describes it): the workers'
heartbeat rows (``live_workers``), the trials' leases (``trial_leases``) and PostgreSQL
advisory locks. All times are the database's clock (``clock_timestamp()``).

**Lock order.** Every transaction that locks or writes a trial's ``trial_leases`` row locks the
trial's ``trials`` row first: :func:`take` (``FOR UPDATE``, then the lease read, inserted or
updated), :func:`request_stop` (called after a :func:`take` in the same transaction), a
replacement's interrupt (the trial updated, then the lease deleted) and every commit of a
worker's writer (:func:`lock_trials` ``FOR NO KEY UPDATE``, then :func:`held_leases`
``FOR SHARE``). Transactions that touch only leases (:func:`release`, :func:`clear_request`)
hold no trial lock and wait for nothing but leases.

Functions take an open connection or session and never commit, except :func:`try_name_lock`
and :func:`heartbeat`, which run on the worker's own long-lived connection (autocommit) and
commit there.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from typing import NamedTuple

from sqlalchemy import ColumnElement, Connection, and_, delete, func, or_, select, text, update
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.orm import Session

from app.data.hosting_models import LiveWorker, TrialLease
from app.data.models import Trial, TrialStatus

#: a lease's request that its host hand the trial over when nobody is connected
HANDOVER = "handover"
#: the prefix of a lease's request that its host stop the trial (``stop:<reason>``)
STOP = "stop:"


@dataclass(frozen=True, slots=True)
class Taken:
    """The result of trying to host a trial: ``trial`` (fresh, detached) and who holds it."""

    trial: Trial | None
    holder: str | None  # our name when we have the lease now
    request: str | None = None  # a request left on the lease (a stop from before a takeover)


class LeaseRequest(NamedTuple):
    """A request another worker left on one of our leases."""

    trial_id: int
    request: str


def _interval(seconds: float) -> ColumnElement[object]:
    return func.make_interval(0, 0, 0, 0, 0, 0, seconds)


def _alive() -> ColumnElement[bool]:
    return LiveWorker.expires_at > func.clock_timestamp()


def try_name_lock(conn: Connection, key: int) -> bool:
    """Take the session advisory lock ``key`` on ``conn`` if nobody holds it (committed)."""
    got = conn.execute(text("SELECT pg_try_advisory_lock(:k)"), {"k": key}).scalar()
    conn.commit()
    return bool(got)


@dataclass(frozen=True, slots=True)
class Beat:
    """What a heartbeat found: the requests other workers left on the worker's leases, and
    whether its previous expiry had passed before this renewal took effect (``lapsed``: by the
    database's clock, the one every taker judges liveness by, so others may have taken its
    trials over in between)."""

    requests: list[LeaseRequest]
    lapsed: bool = False


def heartbeat(
    conn: Connection, name: str, lease_seconds: float, *, host: str, pid: int, started: bool
) -> Beat:
    """Push the worker's expiry ``lease_seconds`` ahead (its row written if new; ``started``:
    its start time too) and commit; the requests other workers left on its leases, and whether
    the expiry it pushed had passed already.

    On an autocommit connection (the heartbeat's own) the renewal is one statement that commits
    as it ends, so a worker frozen mid-heartbeat holds no lock on its row. Takers see the new
    expiry only once it has committed, so the old one is compared with the database's clock
    read after that: a lapse is never missed (at worst one ending within the microseconds of
    the commit is reported too)."""
    previous = select(LiveWorker.expires_at).where(LiveWorker.name == name).cte("previous")
    expires = func.clock_timestamp() + _interval(lease_seconds)
    values = {"expires_at": expires, "host": host, "pid": pid}
    if started:
        values["started_at"] = func.clock_timestamp()
    stmt = (
        pg_insert(LiveWorker)
        .values({"name": name, "started_at": func.clock_timestamp(), **values})
        .on_conflict_do_update(index_elements=[LiveWorker.name], set_=values)
        .add_cte(previous)
        .returning(select(previous.c.expires_at).scalar_subquery())
    )
    expired_at = conn.execute(stmt).scalar()
    conn.commit()
    now = conn.execute(select(func.clock_timestamp())).scalar_one()
    rows = conn.execute(
        select(TrialLease.trial_id, TrialLease.request).where(
            TrialLease.worker == name, TrialLease.request.is_not(None)
        )
    ).all()
    conn.commit()
    requests = [LeaseRequest(int(r[0]), str(r[1])) for r in rows]
    return Beat(requests, expired_at is not None and expired_at <= now)


def clear_request(s: Session, name: str, trial_id: int) -> None:
    s.execute(
        update(TrialLease)
        .where(TrialLease.trial_id == trial_id, TrialLease.worker == name)
        .values(request=None)
    )


def take(s: Session, trial_id: int, name: str, *, ask: bool = True) -> Taken:
    """Host ``trial_id`` if nobody alive does (in ``s``'s transaction; the caller commits).

    The trial's row is locked first, so two workers trying at once take turns. When a live
    worker holds it and ``ask``, a handover is requested of it.
    """
    trial = s.execute(select(Trial).where(Trial.id == trial_id).with_for_update()).scalar()
    if trial is None or trial.status not in (
        TrialStatus.PENDING, TrialStatus.RUNNING, TrialStatus.PAUSED
    ):  # fmt: skip
        return Taken(trial, None)
    row = s.execute(
        select(TrialLease.worker, TrialLease.request, func.coalesce(_alive(), False))
        .outerjoin(LiveWorker, LiveWorker.name == TrialLease.worker)
        .where(TrialLease.trial_id == trial_id)
    ).first()
    now = func.clock_timestamp()
    if row is None:
        s.add(TrialLease(trial_id=trial_id, worker=name, acquired_at=now))
        s.flush()
        return Taken(trial, name)
    holder, request, alive = row
    if holder == name or not alive:
        kept = request if request and request.startswith(STOP) else None
        s.execute(
            update(TrialLease)
            .where(TrialLease.trial_id == trial_id)
            .values(worker=name, acquired_at=now, request=kept)
        )
        return Taken(trial, name, kept)
    if ask and request is None:
        s.execute(
            update(TrialLease).where(TrialLease.trial_id == trial_id).values(request=HANDOVER)
        )
    return Taken(trial, holder, request)


def request_stop(s: Session, trial_id: int, reason: str) -> str | None:
    """Ask the live host of ``trial_id`` to stop it; its name, or None when nobody alive hosts
    it (then the caller should host it and stop it itself)."""
    row = s.execute(
        select(TrialLease.worker)
        .join(LiveWorker, LiveWorker.name == TrialLease.worker)
        .where(TrialLease.trial_id == trial_id, _alive())
    ).first()
    if row is None:
        return None
    s.execute(
        update(TrialLease)
        .where(TrialLease.trial_id == trial_id)
        .values(request=f"{STOP}{reason}"[:500])
    )
    return str(row[0])


def release(s: Session, name: str, trial_ids: list[int]) -> None:
    if trial_ids:
        s.execute(
            delete(TrialLease).where(TrialLease.worker == name, TrialLease.trial_id.in_(trial_ids))
        )


def release_all(s: Session, name: str) -> None:
    """A graceful stop: every lease and the heartbeat row go, so others take over at once."""
    s.execute(delete(TrialLease).where(TrialLease.worker == name))
    s.execute(delete(LiveWorker).where(LiveWorker.name == name))


def own_leases(s: Session, name: str) -> list[int]:
    return [int(t) for t in s.scalars(select(TrialLease.trial_id).where(TrialLease.worker == name))]


def orphans(s: Session, *, pause_limit: float, grace: float, limit: int = 100) -> list[int]:
    """Trials that need a host although no participant asks for one: paused or running ones
    whose host is gone (``grace`` seconds past its expiry, or no lease at all), and pending ones
    older than the pause limit (to be marked invalid)."""
    now = func.clock_timestamp()
    lease = (
        select(TrialLease.trial_id, LiveWorker.expires_at)
        .outerjoin(LiveWorker, LiveWorker.name == TrialLease.worker)
        .subquery()
    )
    gone = or_(
        lease.c.trial_id.is_(None),
        lease.c.expires_at.is_(None),
        lease.c.expires_at < now - _interval(grace),
    )
    stale_pending = and_(
        Trial.status == TrialStatus.PENDING,
        Trial.created_at < now - _interval(pause_limit),
        or_(lease.c.trial_id.is_(None), lease.c.expires_at.is_(None), lease.c.expires_at < now),
    )
    stmt = (
        select(Trial.id)
        .outerjoin(lease, lease.c.trial_id == Trial.id)
        .where(
            or_(
                and_(Trial.status.in_([TrialStatus.RUNNING, TrialStatus.PAUSED]), gone),
                stale_pending,
            )
        )
        .order_by(Trial.id)
        .limit(limit)
    )
    return [int(t) for t in s.scalars(stmt)]


def lock_trials(conn: Connection, trial_ids: Collection[int]) -> None:
    """Lock the trials' rows ``FOR NO KEY UPDATE`` (the lock an ``UPDATE trials`` takes), in id
    order, until the transaction ends."""
    ids = sorted(trial_ids)
    conn.execute(
        select(Trial.id).where(Trial.id.in_(ids)).order_by(Trial.id).with_for_update(key_share=True)
    ).all()


def held_leases(conn: Connection, worker: str, trial_ids: Collection[int]) -> set[int]:
    """Which of the trials ``worker`` holds the lease of, those lease rows locked ``FOR SHARE``
    (no other worker takes them over until the transaction ends)."""
    return set(
        conn.scalars(
            select(TrialLease.trial_id)
            .where(TrialLease.worker == worker, TrialLease.trial_id.in_(sorted(trial_ids)))
            .with_for_update(read=True)
        )
    )


def xact_lock(s: Session, key: tuple[int, int]) -> None:
    """Hold the PostgreSQL advisory lock ``key`` until ``s``'s transaction ends."""
    a, b = key
    s.execute(text("SELECT pg_advisory_xact_lock(:a, :b)"), {"a": a, "b": b})


def try_lock(conn: Connection, key: tuple[int, int]) -> bool:
    """Take the session advisory lock ``key`` on ``conn`` if nobody holds it."""
    a, b = key
    return bool(
        conn.execute(text("SELECT pg_try_advisory_lock(:a, :b)"), {"a": a, "b": b}).scalar()
    )


def unlock_all(conn: Connection) -> None:
    """Give up every session advisory lock ``conn`` holds."""
    conn.execute(text("SELECT pg_advisory_unlock_all()"))


__all__ = [
    "HANDOVER",
    "STOP",
    "Beat",
    "LeaseRequest",
    "Taken",
    "clear_request",
    "heartbeat",
    "held_leases",
    "lock_trials",
    "orphans",
    "own_leases",
    "release",
    "release_all",
    "request_stop",
    "take",
    "try_lock",
    "try_name_lock",
    "unlock_all",
    "xact_lock",
]
