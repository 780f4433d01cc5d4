"""The baselines the filter is compared with: a constant at the reported trust, a regression on
recent command counts, and a Beta model on complies and refusals (Guo & Yang 2021)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from app.trust.design import TrialLog
from app.trust.events import COMPLY, HUMAN, INQUIRE, INSTRUCT, REFUSE
from app.validity.estimates import BAND, HALF_STEP, Estimates, trial_windows
from app.validity.generators import (
    ROBOTS,
)
from app.validity.synthetic import SyntheticParticipant


def constant_baseline(p: SyntheticParticipant, window: float = 10.0) -> Estimates:
    """The trust reported after practice, held for every window of every trial."""
    out = Estimates()
    for trial in p.trials:
        for t_k, _ in trial_windows(trial.log, window):
            for r in ROBOTS:
                out.add(trial.log.trial, t_k, r, p.reported[r])
    return out


def fixed_baseline(p: SyntheticParticipant, value: float, window: float = 10.0) -> Estimates:
    """One value for every robot at every window end: 0.5 (no information at all), or the
    population's mean trust (the mean of the pilot's reports)."""
    out = Estimates()
    for trial in p.trials:
        for t_k, _ in trial_windows(trial.log, window):
            for r in ROBOTS:
                out.add(trial.log.trial, t_k, r, value)
    return out


def population_mean(reported: Mapping[str, Mapping[str, float]]) -> float:
    """The mean of the pilot's reports over trials and robots."""
    return float(np.mean([g for trial in reported.values() for g in trial.values()]))


def _counts(log: TrialLog, robot: str, t: float, memory: float) -> tuple[int, int]:
    inq = ins = 0
    for e in log.events:
        if t - memory < e.time <= t and e.sender == HUMAN and e.receiver == robot:
            inq += e.type == INQUIRE
            ins += e.type == INSTRUCT
    return inq, ins


@dataclass(frozen=True)
class CountRegression:
    """Trust = a + b·(inquiries) + c·(instructions) to the robot in the last `memory` seconds,
    fitted by least squares on the pilot's practice windows against the reported trust."""

    coef: tuple[float, float, float]
    memory: float = 30.0

    @classmethod
    def fit(
        cls,
        logs: Sequence[TrialLog],
        reported: Mapping[str, Mapping[str, float]],
        window: float = 10.0,
        memory: float = 30.0,
    ) -> CountRegression:
        rows, y = [], []
        for log in logs:
            for t_k, _ in trial_windows(log, window):
                for r in ROBOTS:
                    rows.append((1.0, *_counts(log, r, t_k, memory)))
                    y.append(reported[log.trial][r])
        coef, *_ = np.linalg.lstsq(np.array(rows), np.array(y), rcond=None)
        return cls((float(coef[0]), float(coef[1]), float(coef[2])), memory)

    def run(self, p: SyntheticParticipant, window: float = 10.0) -> Estimates:
        a, b, c = self.coef
        out = Estimates()
        for trial in p.trials:
            for t_k, _ in trial_windows(trial.log, window):
                for r in ROBOTS:
                    inq, ins = _counts(trial.log, r, t_k, self.memory)
                    out.add(trial.log.trial, t_k, r, min(max(a + b * inq + c * ins, 0.0), 1.0))
        return out


#: The Beta model's prior strength (in outcomes) around the reported trust.
BETA_PRIOR_STRENGTH = 5.0


def beta_baseline(
    p: SyntheticParticipant,
    window: float = 10.0,
    strength: float = BETA_PRIOR_STRENGTH,
    w_success: float = 1.0,
    w_failure: float = 1.0,
) -> Estimates:
    """Trust ~ Beta(alpha, beta) (Guo & Yang 2021): alpha grows by `w_success` at each comply,
    beta by `w_failure` at each refuse; starts at mean = the reported trust with `strength`
    outcomes' weight, and carries over between trials."""
    from scipy.stats import beta as beta_dist

    ab = {r: [strength * p.reported[r], strength * (1.0 - p.reported[r])] for r in ROBOTS}
    for r in ROBOTS:  # a report of 0 or 1 keeps a proper Beta
        ab[r] = [max(ab[r][0], 0.05), max(ab[r][1], 0.05)]
    out = Estimates()
    for trial in p.trials:
        for t_k, batch in trial_windows(trial.log, window):
            for e in batch:
                if e.receiver == HUMAN and e.sender in ab:
                    if e.type == COMPLY:
                        ab[e.sender][0] += w_success
                    elif e.type == REFUSE:
                        ab[e.sender][1] += w_failure
            for r in ROBOTS:
                a, b = ab[r]
                lo, hi = beta_dist.ppf(BAND, a, b)
                # the grid methods' band is widened by half a step; a continuous band is not
                out.add(trial.log.trial, t_k, r, a / (a + b), lo + HALF_STEP, hi - HALF_STEP)
    return out


#: the baselines, in the order of the table
BASELINES = ("constant", "constant 0.5", "population mean", "count regression", "beta")


__all__ = [
    "BASELINES",
    "BETA_PRIOR_STRENGTH",
    "CountRegression",
    "beta_baseline",
    "constant_baseline",
    "fixed_baseline",
    "population_mean",
]
