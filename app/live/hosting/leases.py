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
trial's ``trials`` row first (:mod:`app.data.repositories.hosting`, where the tables' queries
are, spells it out): a takeover, a stop request, a replacement's interrupt and every commit of
a worker's writer (:func:`app.live.storage.committer.check_leases`). So a console ending,
excluding or withdrawing a trial that another worker hosts, or a newcomer asking for a
handover, waits for the host's commit (or it for them) and never deadlocks with it.

This module holds the settings, the lock keys and the worker's registration; the lease
functions are the repository's, run (blocking) in the manager's lease thread. SQLite stays
single-process (``mode = "single"``: no leases, the process hosts everything).
"""

from __future__ import annotations

import hashlib
import os
import socket
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import Connection
from sqlalchemy.orm import Session

from app.data.repositories import hosting as hosting_repo
from app.data.repositories.hosting import Beat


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


def name_key(name: str) -> int:
    """The advisory-lock key of a worker name (a signed 64-bit integer)."""
    return int.from_bytes(
        hashlib.blake2b(name.encode(), digest_size=8).digest(), "big", signed=True
    )


def register(conn: Connection, name: str, lease_seconds: float) -> Beat:
    """Take the worker's name lock on ``conn`` (kept open for the worker's life, in autocommit
    mode) and write its heartbeat row (``lapsed`` when a row of that name had expired before)."""
    if conn.dialect.name != "postgresql":
        raise HostingError("shared hosting needs PostgreSQL (SQLite serves one process)")
    if not hosting_repo.try_name_lock(conn, name_key(name)):
        raise HostingError(f"another worker named {name!r} is running on this database")
    return heartbeat(conn, name, lease_seconds, started=True)


def heartbeat(conn: Connection, name: str, lease_seconds: float, *, started: bool = False) -> Beat:
    """Push the worker's expiry ahead; the requests other workers left on its leases, and
    whether the expiry it pushed had passed already (the repository's :func:`heartbeat
    <app.data.repositories.hosting.heartbeat>`)."""
    return hosting_repo.heartbeat(
        conn,
        name,
        lease_seconds,
        host=socket.gethostname()[:255],
        pid=os.getpid(),
        started=started,
    )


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
        hosting_repo.xact_lock(s, lock_key(kind, key))


__all__ = [
    "HostingError",
    "HostingSettings",
    "heartbeat",
    "lock_key",
    "name_key",
    "register",
    "xact_lock",
]
