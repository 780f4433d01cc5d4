"""Login attempt limits kept in the database, so that every worker shares them and a restart
keeps them (no web code: the login route calls these).

An attempt is counted *before* its password is verified, in its own committed transaction, so
concurrent attempts cannot all pass a check made before any of them is counted. Each key (an
address, an account from an address, an account from browsers it has not logged in from, an
account from one known browser) has a count per one-minute period and the count of the period
before; the limit applies to the sliding estimate ``previous · (1 − elapsed) + current``
(a moving window without storing every attempt). A refused attempt is not counted, so a key
comes free as its attempts age, however long an attacker keeps knocking.

The count is one upsert (``app.data.repositories.login_throttle``), atomic under concurrency
on SQLite and PostgreSQL; an attempt over a limit takes its count back in the same
transaction. Keys are always hit in the same order, so two attempts never wait on each
other's rows in opposite orders.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from sqlalchemy.orm import Session

from app.data.repositories import login_throttle as repo

PERIOD = 60  # seconds: every login limit is "per minute"


@dataclass(frozen=True, slots=True)
class Key:
    """One counted key and its limit (attempts per minute)."""

    name: str
    limit: int


def estimate(attempts: int, previous: int, elapsed: float) -> float:
    """The sliding-window estimate of attempts in the last minute, ``elapsed`` (0..1) into the
    current period."""
    return previous * (1.0 - elapsed) + attempts


def _retry_after(attempts: int, previous: int, limit: int, elapsed: float) -> int:
    """Whole seconds until one more attempt would be within ``limit``."""
    if attempts + 1 > limit:  # the current period alone is full: wait for the next one
        return max(1, math.ceil((1.0 - elapsed) * PERIOD))
    # the previous period's share must fall to limit - attempts - 1
    room = limit - attempts - 1
    needed = 1.0 - room / previous  # elapsed fraction at which previous·(1-e) <= room
    return max(1, math.ceil((needed - elapsed) * PERIOD))


def hit(s: Session, keys: Sequence[Key], *, now: float | None = None) -> tuple[str, int] | None:
    """Count one attempt under every key, in order; None if all allow it, else the refusing
    key and the seconds to wait (the attempt is then counted under none). Commit before
    verifying."""
    now = time.time() if now is None else now
    period, into = divmod(now, PERIOD)
    elapsed = into / PERIOD
    counted: list[str] = []
    for key in keys:
        attempts, previous = repo.count_attempt(s, key.name, int(period))
        if estimate(attempts, previous, elapsed) > key.limit:
            counted.append(key.name)
            for name in counted:
                repo.uncount_attempt(s, name)
            return key.name, _retry_after(attempts - 1, previous, key.limit, elapsed)
        counted.append(key.name)
    return None


def clear(s: Session, names: Sequence[str]) -> None:
    """Forget the attempts of these keys (after a successful login)."""
    if names:
        repo.delete_keys(s, names)


def prune(s: Session, *, now: float | None = None) -> int:
    """Delete the keys whose counts are too old to matter; returns how many."""
    now = time.time() if now is None else now
    period = int(now // PERIOD)
    return repo.delete_before(s, period - 1)


class RefusalCache:
    """This process's memory of keys refused until a time, so that an attacker's repeated
    attempts are answered 429 without a database write. Only a cache: the database decides."""

    def __init__(self, max_keys: int = 10_000, clock: Callable[[], float] = time.monotonic):
        self.max_keys = max_keys
        self._clock = clock
        self._until: OrderedDict[str, float] = OrderedDict()

    def wait(self, names: Sequence[str]) -> int | None:
        now = self._clock()
        waits = []
        for name in names:
            until = self._until.get(name)
            if until is None:
                continue
            if until <= now:
                del self._until[name]
            else:
                waits.append(until - now)
        return max(1, math.ceil(max(waits))) if waits else None

    def refuse(self, name: str, seconds: int) -> None:
        self._until[name] = self._clock() + seconds
        self._until.move_to_end(name)
        while len(self._until) > self.max_keys:
            self._until.popitem(last=False)

    def forget(self, names: Sequence[str]) -> None:
        for name in names:
            self._until.pop(name, None)


__all__ = ["PERIOD", "Key", "RefusalCache", "clear", "estimate", "hit", "prune"]
