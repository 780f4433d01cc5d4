"""The filter over whole trial logs (offline inference): a trial's windows (`window_bounds`)
and `run_filter`, which feeds a `TrustFilter` every event and closes every window."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from app.trust.design import TrialLog
from app.trust.events import HUMAN
from app.trust.filter import TrustFilter, WindowResult

#: A final boundary closer than this fraction of T to the trial end is merged into the end.
BOUNDARY_SLACK = 1e-9


def window_bounds(start: float, end: float, window: float) -> list[float]:
    """Window ends t_1, ..., t_K of a trial: start + k·T while before `end`, then `end`.

    A boundary closer than ``BOUNDARY_SLACK·T`` to the end is merged into it; a zero-length
    trial has no window (its events are never scored by the filter).
    """
    if not window > 0:
        raise ValueError(f"window length must be positive, got {window}")
    if not end > start:
        return []  # a zero-length trial has no window
    bounds: list[float] = []
    k = 1
    while True:
        t = start + k * window
        if t >= end - BOUNDARY_SLACK * window:
            break
        bounds.append(t)
        k += 1
    bounds.append(end)
    return bounds


def run_filter(
    trials: Sequence[TrialLog],
    theta: Mapping[str, float] | Sequence[float] | np.ndarray,
    *,
    robots: Sequence[str] | None = None,
    window: float = 10.0,
    g0: Mapping[str, Mapping[str, float]] | None = None,
    probes: Mapping[str, Mapping[str, float]] | None = None,
    **kwargs: Any,
) -> Iterator[WindowResult]:
    """Run a TrustFilter over whole trials (in the given order); yield every window's results.

    ``g0[trial][robot]`` is the reported trust for the "reported" prior; ``probes[trial][robot]``
    the trust probe answered after a trial, taken as an observation (``observe_probe``). `robots` is the risk
    set; by default the robots of `g0` and of the events, or with no `g0` the SPEC team when
    the events name only its robots (``app.trust.design.risk_set``), so that a robot without
    events keeps its likelihood. Other keyword arguments go to TrustFilter (human, memory,
    drift, prior, risk, carry_over).
    """
    from app.trust.design import check_robots, risk_set

    human = str(kwargs.get("human", HUMAN))
    trials = list(trials)
    if robots is None:
        named = {r for g in g0.values() for r in g} if g0 else None
        robots = risk_set(trials, human, named)
    robots = check_robots(trials, robots, human)
    filt = TrustFilter(theta, robots, **kwargs)
    for trial in trials:
        filt.start_trial(trial.trial, trial.start, g0[trial.trial] if g0 is not None else None)
        events = trial.events
        i = 0
        for t_k in window_bounds(trial.start, trial.end, window):
            while i < len(events) and events[i].time <= t_k:
                filt.add(events[i])
                i += 1
            yield from filt.end_window(t_k)
        filt.end_trial(trial.end)
        if probes is not None and trial.trial in probes:
            filt.observe_probe(probes[trial.trial])


__all__ = ["BOUNDARY_SLACK", "run_filter", "window_bounds"]
