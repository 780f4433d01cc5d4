"""A method's estimates of trust at every window end, and the 80% band of a grid posterior."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from app.trust.design import TrialLog
from app.trust.offline import window_bounds
from app.trust.risk import GRID

if TYPE_CHECKING:
    from app.validity.synthetic import SyntheticParticipant

#: Half the grid step: a grid point stands for trust within this of it (coverage).
HALF_STEP = 0.05
BAND = (0.1, 0.9)


@dataclass(frozen=True)
class Estimates:
    """One method's estimates at every window end of one participant's trials."""

    trial: list[str] = field(default_factory=list)
    time: list[float] = field(default_factory=list)
    robot: list[str] = field(default_factory=list)
    level: list[float] = field(default_factory=list)
    lo: list[float] = field(default_factory=list)  # NaN: the method has no band
    hi: list[float] = field(default_factory=list)

    def add(
        self,
        trial: str,
        t: float,
        robot: str,
        level: float,
        lo: float = math.nan,
        hi: float = math.nan,
    ) -> None:
        self.trial.append(trial)
        self.time.append(t)
        self.robot.append(robot)
        self.level.append(float(level))
        self.lo.append(float(lo))
        self.hi.append(float(hi))


def trial_windows(log: TrialLog, window: float) -> Iterator[tuple[float, list]]:
    """(t_k, the events of window k) of a trial."""
    events, i = log.events, 0
    for t_k in window_bounds(log.start, log.end, window):
        batch = []
        while i < len(events) and events[i].time <= t_k:
            batch.append(events[i])
            i += 1
        yield t_k, batch


def band(posterior: np.ndarray, grid: np.ndarray = GRID) -> tuple[float, float]:
    """The central 80% band of a grid posterior: its 0.1 and 0.9 quantiles."""
    cdf = np.cumsum(posterior)
    lo = grid[int(np.searchsorted(cdf, BAND[0] - 1e-12))]
    hi = grid[int(np.searchsorted(cdf, BAND[1] - 1e-12))]
    return float(lo), float(hi)


def window_estimates(
    p: SyntheticParticipant,
    window: float,
    per_robot: Mapping[str, Mapping[tuple[str, float], tuple[float, float, float]]],
) -> Estimates:
    """A posterior's ``{robot: {(trial, t_k): (mean, q0.1, q0.9)}}`` as a method's estimates at
    every window end (its band on the table's grid: half a step wider each side)."""
    out = Estimates()
    for trial in p.trials:
        for t_k, _ in trial_windows(trial.log, window):
            for r, posteriors in per_robot.items():
                mean, lo, hi = posteriors[(trial.log.trial, t_k)]
                out.add(trial.log.trial, t_k, r, mean, lo + HALF_STEP, hi - HALF_STEP)
    return out


__all__ = ["BAND", "HALF_STEP", "Estimates", "band", "trial_windows", "window_estimates"]
