"""Exact simulation of event logs from the relational event model (for tests and benchmarks).

Between events the statistics are constant (SPEC §3), so with trust piecewise constant the
hazard of every dyad is constant between consecutive "fixed" times (an event, a scheduled robot
reply, a trust change, the trial end). The next human command is drawn as an exponential
waiting time from the total rate; if it falls after the next fixed time, time moves to that
point (memorylessness) and the draw is repeated. Each command gets a robot reply ``reply_delay``
seconds later (``report`` to an inquire; ``comply`` or ``refuse`` to an instruct), an exogenous
event that moves the statistics.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from app.constants import ROBOTS
from app.trust.design import TrialLog
from app.trust.errors import NumericalError
from app.trust.events import COMPLY, HUMAN, INQUIRE, REFUSE, REPORT, RelationalEvent
from app.trust.statistics import StatisticsTracker

TrustPath = Mapping[str, float] | Callable[[float], Mapping[str, float]]


def simulate_trial(
    theta: np.ndarray,
    trust: TrustPath,
    rng: np.random.Generator,
    *,
    trial: str = "1",
    start: float = 0.0,
    end: float = 300.0,
    robots: Sequence[str] = ROBOTS,
    human: str = HUMAN,
    memory: float = 30.0,
    reply_delay: float | None = 1.0,
    p_comply: float = 0.5,
    trust_breaks: Sequence[float] = (),
    max_rate: float = 1e3,
) -> TrialLog:
    """One trial simulated from `theta`; `trust` is fixed per robot or a function of time.

    A function of time must be constant between consecutive `trust_breaks` (it is read at
    the start of each piece). ``reply_delay=None`` simulates no robot replies.
    """
    theta = np.asarray(theta, dtype=float)
    if callable(trust):
        trust_at: Callable[[float], Mapping[str, float]] = trust
    else:
        constant = dict(trust)

        def trust_at(_t: float) -> Mapping[str, float]:
            return constant

    tracker = StatisticsTracker(robots, human=human, memory=memory)
    breaks = deque(sorted(b for b in trust_breaks if start < b < end))
    pending: deque[RelationalEvent] = deque()
    events: list[RelationalEvent] = []
    t = start

    def push(event: RelationalEvent) -> None:
        tracker.add(event)
        events.append(event)

    while True:
        while breaks and breaks[0] <= t:
            breaks.popleft()
        rates = tracker.rates(theta, trust_at(t))
        total = float(rates.sum())
        if not total < max_rate:
            raise NumericalError(
                f"the simulated process explodes (total rate {total:g}/s at t={t:g}): "
                "theta is self-exciting; lower inertia or reciprocity"
            )
        next_fixed = min(
            pending[0].time if pending else math.inf, breaks[0] if breaks else math.inf, end
        )
        wait = rng.exponential(1.0 / total) if total > 0 else math.inf
        if t + wait < next_fixed:
            t = t + wait
            d = int(rng.choice(len(rates), p=rates / total))
            _, robot, kind = tracker.dyads[d]
            push(RelationalEvent(t, human, robot, kind))
            if reply_delay is not None and t + reply_delay <= end:
                comply = COMPLY if rng.random() < p_comply else REFUSE
                reply = REPORT if kind == INQUIRE else comply
                pending.append(RelationalEvent(t + reply_delay, robot, human, reply))
            continue
        t = next_fixed
        if pending and pending[0].time == t:
            push(pending.popleft())
            continue
        if t >= end:
            break
    return TrialLog(trial, start, end, tuple(events))


def simulate_trials(
    theta: np.ndarray,
    trust: Mapping[str, Mapping[str, float]],
    rng: np.random.Generator,
    *,
    duration: float = 300.0,
    **kwargs: Any,
) -> list[TrialLog]:
    """One simulated trial per key of ``trust`` (trial id -> robot -> G), each of `duration`."""
    return [
        simulate_trial(theta, g, rng, trial=tid, start=0.0, end=duration, **kwargs)
        for tid, g in trust.items()
    ]


__all__ = ["simulate_trial", "simulate_trials"]
