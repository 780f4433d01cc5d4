"""The ground truth a synthetic participant leaves: its latent trust per robot per window."""

from __future__ import annotations

import bisect
from collections.abc import Mapping, Sequence
from typing import Any

#: (view time, {robot: trust}) of every tick interval a player decided on, in time order
TrustLog = Sequence[tuple[float, Mapping[str, float]]]


def trust_windows(
    log: TrustLog, robots: Sequence[str], window: float, end: float
) -> list[dict[str, Any]]:
    """Latent trust per robot per window `(t_{k-1}, t_k]` of length `window` (the filter's).

    The trust decided on at view time `t` is in force from `t` until the next decision
    (piecewise constant; views that skipped ticks leave the last value in force; the first
    value stands for the time before it too). Per window: `trust_mean`, its time average, and
    `trust_end`, the value in force at the window's end. The last window ends at `end`.
    """
    if not log:
        return []
    times = [t for t, _ in log]
    n = len(log)
    rows: list[dict[str, Any]] = []
    k = 1
    while (k - 1) * window < end - 1e-9:
        a, b = (k - 1) * window, min(k * window, end)
        acc = dict.fromkeys(robots, 0.0)
        # only the values in force during (a, b] can overlap it: from the last one that
        # starts by `a` to the last one that starts before `b` (summed in log order)
        first = max(0, bisect.bisect_right(times, a) - 1)
        stop_at = max(1, bisect.bisect_left(times, b))
        for i in range(first, min(stop_at, n)):
            start = a if i == 0 else times[i]
            stop = times[i + 1] if i + 1 < n else end
            overlap = min(stop, b) - max(start, a)
            if overlap > 0:
                levels = log[i][1]
                for r in robots:
                    acc[r] += overlap * levels[r]
        # the value in force at the window's end: the last one decided before it
        last = log[max(0, bisect.bisect_left(times, b - 1e-12) - 1)][1]
        span = b - a
        rows += [
            {
                "robot": r,
                "window": k,
                "t_start": a,
                "t_end": b,
                "trust_mean": acc[r] / span if span > 0 else last[r],
                "trust_end": last[r],
            }
            for r in robots
        ]
        k += 1
    return rows


__all__ = ["TrustLog", "trust_windows"]
