"""Login attempt limits: failures per key (an account, a client address) in a sliding window."""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable


class FailureLimiter:
    """At most `max_failures` failed attempts per key in `window` seconds; then refuse until the
    oldest failure leaves the window. Memory is bounded: at most `max_keys` keys are kept (the
    least recently failed are forgotten first)."""

    def __init__(
        self,
        max_failures: int = 5,
        window: float = 60.0,
        *,
        max_keys: int = 10_000,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.max_failures = max_failures
        self.window = window
        self.max_keys = max_keys
        self._clock = clock
        self._failures: dict[str, deque[float]] = {}

    def _recent(self, key: str) -> deque[float] | None:
        failures = self._failures.get(key)
        if failures is None:
            return None
        cutoff = self._clock() - self.window
        while failures and failures[0] <= cutoff:
            failures.popleft()
        if not failures:
            del self._failures[key]
            return None
        return failures

    def retry_after(self, key: str) -> int | None:
        """Seconds until `key` may try again, or None if it may try now."""
        failures = self._recent(key)
        if failures is None or len(failures) < self.max_failures:
            return None
        return max(1, math.ceil(failures[0] + self.window - self._clock()))

    def fail(self, key: str) -> None:
        failures = self._recent(key) or deque()
        failures.append(self._clock())
        self._failures.pop(key, None)
        self._failures[key] = failures  # most recent last
        while len(self._failures) > self.max_keys:
            del self._failures[next(iter(self._failures))]

    def clear(self, key: str) -> None:
        self._failures.pop(key, None)


__all__ = ["FailureLimiter"]
