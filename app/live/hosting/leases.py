"""Several server processes on one PostgreSQL database: which one hosts which trial.

With ``hosting.mode = "shared"`` every ``sartrust serve`` process (a *worker*) may host any
trial, because a trial's room can be rebuilt from the database (:func:`app.live.trials.recovery.replay`);
exactly one worker hosts a trial at a time. The tables are :mod:`app.data.hosting_models`:

- each worker has a ``live_workers`` row whose ``expires_at`` its heartbeat pushes
  ``lease_seconds`` ahead every ``renew_seconds`` (the database's clock, so machines' clocks
  need not agree);
- a trial's ``trial_leases`` row names its host; it is valid while that worker's heartbeat has
  not expired. A worker takes a lease (a row lock on the trial serialises takers) when a
  participant's socket reaches it, or when its sweep finds a trial whose host is gone;
- a worker that cannot renew its heartbeat for ``lease_seconds - fence_margin`` seconds drops
  every room it hosts before anyone else may take them over (self-fencing); so does one whose
  heartbeat finds that its expiry had passed, by the database's clock, before the renewal
  (others may have taken its trials meanwhile: a frozen process, a stalled connection);
- a worker holds a session advisory lock on its name for its whole life, so a second process with
  the same name refuses to start, and a restarted worker (same name) takes its own leases back at
  once.

**Lock order.** Every transaction that locks or writes a trial's ``trial_leases`` row locks the
trial's ``trials`` row first: :func:`take` (``FOR UPDATE``, then the lease read, inserted or
updated, and :func:`request_stop`'s request written), a replacement's interrupt (the trial
updated, then the lease deleted) and every commit of a worker's writer
(:func:`app.live.storage.committer.check_leases`: the trials ``FOR NO KEY UPDATE``, then their leases
``FOR SHARE``). So a console ending, excluding or withdrawing a trial that another worker hosts,
or a newcomer asking for a handover, waits for the host's commit (or it for them) and never
deadlocks with it. Transactions that touch only leases (:func:`release`, :func:`clear_request`)
hold no trial lock and wait for nothing but leases.

The functions here are blocking database work, run in the manager's lease thread. SQLite stays
single-process (``mode = "single"``: no leases, the process hosts everything).
"""

from __future__ import annotations

import hashlib
import os
import socket
from dataclasses import dataclass
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import ColumnElement, Connection, and_, delete, func, or_, select, text, update
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.orm import Session

from app.data.hosting_models import LiveWorker, TrialLease
from app.data.models import Trial, TrialStatus

HANDOVER = "handover"
STOP = "stop:"


class HostingSettings(BaseModel):
    """How this process shares the hosting of trials with others (``SARTRUST_HOSTING__<NAME>``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: Literal["single", "shared"] = Field(
        "single",
        description="'single': this process hosts every trial (SQLite or PostgreSQL); "
        "'shared': several processes share a PostgreSQL database, each trial held by a lease",
    )
    worker_name: str | None = Field(
        None,
        max_length=128,
        description="this worker's unique name (default HOSTNAME:PORT); a restarted worker with "
        "the same name takes its trials back at once",
    )
    lease_seconds: float = Field(
        10.0,
        gt=0,
        description="a worker's trials may be taken over this long after its last heartbeat",
    )
    renew_seconds: float = Field(2.0, gt=0, description="heartbeat period")
    fence_margin: float = Field(
        3.0, ge=0, description="a worker unable to renew stops hosting this long before expiry"
    )
    wait_seconds: float | None = Field(
        None,
        gt=0,
        description="how long a socket waits for another worker to hand its trial over "
        "(default lease_seconds + 2 renewals)",
    )
    sweep_seconds: float = Field(
        5.0, gt=0, description="how often a worker looks for trials whose host is gone"
    )

    @property
    def shared(self) -> bool:
        return self.mode == "shared"

    def name(self, port: int | None = None) -> str:
        return self.worker_name or f"{socket.gethostname()}:{port or os.getpid()}"

    @property
    def wait(self) -> float:
        return self.wait_seconds or self.lease_seconds + 2 * self.renew_seconds


class HostingError(RuntimeError):
    """Shared hosting cannot run (wrong database, a worker of the same name already runs)."""


@dataclass(frozen=True, slots=True)
class Beat:
    """What a heartbeat found: the requests other workers left on this worker's leases, and
    whether its previous expiry had passed before this renewal took effect (``lapsed``: by the
    database's clock, the clock every taker judges liveness by, so others may have taken its
    trials over in between)."""

    requests: list[tuple[int, str]]
    lapsed: bool = False


@dataclass(frozen=True, slots=True)
class Taken:
    """The result of trying to host a trial: ``trial`` (fresh, detached) and who holds it."""

    trial: Trial | None
    holder: str | None  # our name when we have the lease now
    request: str | None = None  # a request left on the lease (a stop from before a takeover)


def name_key(name: str) -> int:
    """The advisory-lock key of a worker name (a signed 64-bit integer)."""
    return int.from_bytes(
        hashlib.blake2b(name.encode(), digest_size=8).digest(), "big", signed=True
    )


def _interval(seconds: float) -> object:
    return func.make_interval(0, 0, 0, 0, 0, 0, seconds)


def register(conn: Connection, name: str, lease_seconds: float) -> Beat:
    """Take the worker's name lock on ``conn`` (kept open for the worker's life, in autocommit
    mode) and write its heartbeat row (``lapsed`` when a row of that name had expired before)."""
    if conn.dialect.name != "postgresql":
        raise HostingError("shared hosting needs PostgreSQL (SQLite serves one process)")
    got = conn.execute(text("SELECT pg_try_advisory_lock(:k)"), {"k": name_key(name)}).scalar()
    conn.commit()
    if not got:
        raise HostingError(f"another worker named {name!r} is running on this database")
    return heartbeat(conn, name, lease_seconds, started=True)


def heartbeat(conn: Connection, name: str, lease_seconds: float, *, started: bool = False) -> Beat:
    """Push the worker's expiry ahead; the requests other workers left on its leases, and
    whether the expiry it pushed had passed already.

    On an autocommit connection (the heartbeat's own) the renewal is one statement that commits
    as it ends, so a worker frozen mid-heartbeat holds no lock on its row. Takers see the new
    expiry only once it has committed, so the old one is compared with the database's clock
    read after that: a lapse is never missed (at worst one ending within the microseconds of
    the commit is reported too)."""
    previous = select(LiveWorker.expires_at).where(LiveWorker.name == name).cte("previous")
    expires = func.clock_timestamp() + _interval(lease_seconds)
    values = {"expires_at": expires, "host": socket.gethostname()[:255], "pid": os.getpid()}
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
    return Beat(
        [(int(r[0]), str(r[1])) for r in rows], expired_at is not None and expired_at <= now
    )


def clear_request(s: Session, name: str, trial_id: int) -> None:
    s.execute(
        update(TrialLease)
        .where(TrialLease.trial_id == trial_id, TrialLease.worker == name)
        .values(request=None)
    )


def _alive() -> ColumnElement[bool]:
    return LiveWorker.expires_at > func.clock_timestamp()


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


#: advisory-lock class ids (the first of the two 32-bit keys) of the cross-process locks
LOCK_CLASS = {"migrate": 0x5A51, "demo": 0x5A52, "entry": 0x5A53, "participant": 0x5A54,
              "capacity": 0x5A55, "timeout": 0x5A56}  # fmt: skip


def lock_key(kind: str, key: str) -> tuple[int, int]:
    """The (class, object) advisory-lock key of ``key`` in lock family ``kind``."""
    obj = int.from_bytes(hashlib.blake2b(key.encode(), digest_size=4).digest(), "big", signed=True)
    return LOCK_CLASS[kind], obj


def xact_lock(s: Session, kind: str, key: str) -> None:
    """Hold a PostgreSQL advisory lock until ``s``'s transaction ends (no-op on SQLite, where one
    process serialises everything already)."""
    if s.get_bind().dialect.name == "postgresql":
        a, b = lock_key(kind, key)
        s.execute(text("SELECT pg_advisory_xact_lock(:a, :b)"), {"a": a, "b": b})


__all__ = [
    "HANDOVER",
    "STOP",
    "Beat",
    "HostingError",
    "HostingSettings",
    "Taken",
    "heartbeat",
    "lock_key",
    "orphans",
    "own_leases",
    "register",
    "release",
    "release_all",
    "request_stop",
    "take",
    "xact_lock",
]
