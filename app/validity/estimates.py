"""A method's estimates of trust at every window end, and the 80% band of a grid posterior."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from app.trust.design import TrialLog
from app.trust.offline import window_bounds
from app.trust.risk import GRID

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


__all__ = ["BAND", "HALF_STEP", "Estimates", "band", "trial_windows"]
