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
and :func:`heartbeat`, which run on the worker's own long-lived connection and commit there.
"""

from __future__ import annotations

from collections.abc import Collection

from sqlalchemy import Connection, select

from app.data.hosting_models import TrialLease
from app.data.models import Trial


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


__all__ = [
    "held_leases",
    "lock_trials",
]
