"""What a synthetic participant is: its latent trust path, its trials and their logs.

The generators (:mod:`app.validity.generators`, :mod:`app.validity.participants`) make these;
the estimates, baselines and metrics read them.
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping
from dataclasses import dataclass

from app.trust.design import TrialLog


@dataclass(frozen=True)
class TruePath:
    """Latent trust per robot, piecewise constant: ``values[i]`` holds from ``times[i]`` on."""

    times: tuple[float, ...]
    values: tuple[Mapping[str, float], ...]

    def at(self, t: float) -> Mapping[str, float]:
        return self.values[max(bisect.bisect_right(self.times, t) - 1, 0)]


@dataclass(frozen=True)
class SyntheticTrial:
    log: TrialLog
    truth: TruePath
    probe: Mapping[str, float]  # the per-trial trust probe answered after the trial (0-10 / 10)
    drop_at: float | None = None  # when R1's drop was placed in this trial (None: no drop)
    #: the generator's own record of what moved the participant's trust and of each tick's
    #: command draw, where it keeps one (``participants``: app.validity.participants.Stream);
    #: read only by that generator's limit, never by a method
    stream: object = None

    def drop_threshold(self) -> float | None:
        """The midpoint of R1's latent trust just before and just after the drop."""
        if self.drop_at is None:
            return None
        before = self.truth.at(self.drop_at - 1e-9)["R1"]
        after = self.truth.at(self.drop_at)["R1"]
        return 0.5 * (before + after)


@dataclass(frozen=True)
class SyntheticParticipant:
    pid: str
    reported: Mapping[str, float]  # reported after practice: the filter's G0
    trials: tuple[SyntheticTrial, ...]
    drop_trial: int | None  # index of the trial with R1's drop (None: no drop)
    #: when `reported` was given, on the clock of the trials' ``started_at``/``ended_at``
    #: (None: the generator keeps no real times)
    reported_at: float | None = None


__all__ = ["SyntheticParticipant", "SyntheticTrial", "TruePath"]
