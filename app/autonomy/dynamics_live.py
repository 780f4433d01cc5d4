"""The trust-dynamics filter in the live loop (``trust.model: trust-dynamics``).

`LiveDynamics` wraps `app.trust.dynamics.DynamicsFilter` behind the interface the autonomy loop
uses for the paper's `TrustFilter` (start_trial, add, end_window, end_trial, posterior, risk),
plus `add_outcome` for what the view showed (app.autonomy.seen). One trial per loop, as for the
paper's filter; the carry-over between a condition's trials is the filter's whole state (each
robot's grid over the person's rate offset, baseline and trust, its log normalisers and the
outcomes of it seen), JSON-able (`state`, restored by ``start_trial(state=...)``), so that a
trial started from a stored state continues exactly as one filter run over the condition's
trials would (`tests/simulation/test_live_offline.py`).

A window's result carries the posterior on the paper's 11-point grid (``posterior``: mean
kept, what `trust_windows.posterior` stores and every reader of it expects) and on the model's
own 21 points (``posterior21``, stored in the window's data). The trust level is the posterior
mean (the only risk measure this model takes live).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.trust.dynamics import GRID, DynamicsFilter, DynamicsParams, DynamicsResult, to_coarse
from app.trust.events import HUMAN, RelationalEvent
from app.trust.outcomes import Exposure, Outcome
from app.trust.risk import parse_risk


@dataclass(frozen=True)
class DynamicsWindow:
    """One robot's window of the trust-dynamics filter (the fields of the paper's result)."""

    trial: str
    window: int
    start: float
    end: float
    robot: str
    posterior: np.ndarray  # on the paper's 11 points (mean kept)
    trust_level: float
    trust_mean: float
    n_events: int
    posterior21: np.ndarray  # on the model's 21 points


#: ``to_coarse``'s matrix (the model's 21 points onto the paper's 11, the mean kept), built once:
#: the columns of the identity are its columns
_COARSE = np.column_stack([to_coarse(e) for e in np.eye(len(GRID))])


def _window(r: DynamicsResult) -> DynamicsWindow:
    return DynamicsWindow(
        r.trial,
        r.window,
        r.start,
        r.end,
        r.robot,
        _COARSE @ r.posterior,
        r.trust_level,
        r.trust_mean,
        r.n_events,
        r.posterior,
    )


class LiveDynamics:
    """The trust-dynamics filter of one trial (see the module docstring)."""

    def __init__(
        self,
        params: DynamicsParams,
        robots: Sequence[str],
        *,
        memory: float = 30.0,
        human: str = HUMAN,
    ) -> None:
        self.robots = tuple(robots)
        self.params = params
        # carry_over: a restored state is continued, not restarted
        self.filter = DynamicsFilter(params, self.robots, human=human, memory=memory)
        self.risk = parse_risk("mean")
        self._last: dict[str, DynamicsWindow] = {}

    def start_trial(
        self,
        trial: str,
        start: float = 0.0,
        g0: Mapping[str, float] | None = None,
        *,
        state: Mapping[str, Mapping[str, Any]] | None = None,
        reports: Mapping[str, float] | None = None,
        gap: float = 0.0,
    ) -> list[DynamicsWindow]:
        """Begin the trial: from a carried `state` (then `reports`, a probe answered after the
        previous trial, are read as reports first), else fresh with `g0` read as a report;
        then `gap` s of relaxation (the real time since the previous trial's end, or since the
        report `g0`, from the trial records: app.study.trials.carry_over)."""
        if state is not None:
            self.restore(state)
            if reports:
                self.filter.observe_report(reports)
            results = self.filter.start_trial(trial, start, None, gap)
        else:
            results = self.filter.start_trial(trial, start, g0, gap)
        return self._keep(results)

    def _keep(self, results: list[DynamicsResult]) -> list[DynamicsWindow]:
        out = [_window(r) for r in results]
        self._last.update((w.robot, w) for w in out)
        return out

    def add(self, event: RelationalEvent) -> None:
        self.filter.add(event)

    def add_outcome(self, outcome: Outcome) -> None:
        self.filter.add_outcome(outcome)

    def add_exposure(self, exposure: Exposure) -> None:
        self.filter.add_exposure(exposure)

    def end_window(self, time: float) -> list[DynamicsWindow]:
        return self._keep(self.filter.end_window(time))

    def end_trial(self, time: float) -> list[DynamicsWindow]:
        return self._keep(self.filter.end_trial(time))

    def posterior(self, robot: str) -> np.ndarray:
        """The last window's posterior of `robot` on the paper's 11 points."""
        return self._last[robot].posterior

    # -- the carried state --------------------------------------------------------------------
    def state(self) -> dict[str, dict[str, Any]]:
        """Per robot: its grid (rate offset × baseline × trust), log normalisers, outcomes seen."""
        core = self.filter.core
        assert core.alpha is not None
        return {
            robot: {
                "alpha": core.alpha[r].tolist(),
                "scale": core.scale[r].tolist(),
                "seen": int(core.seen[r]),
            }
            for r, robot in enumerate(self.robots)
        }

    def restore(self, state: Mapping[str, Mapping[str, Any]]) -> None:
        core = self.filter.core
        core.start()  # the shapes; then every robot's own arrays
        assert core.alpha is not None
        for r, robot in enumerate(self.robots):
            if robot not in state:
                raise ValueError(f"carried trust-dynamics state has no robot {robot}")
            s = state[robot]
            alpha = np.asarray(s["alpha"], dtype=float)
            scale = np.asarray(s["scale"], dtype=float)
            if alpha.shape != core.alpha[r].shape or scale.shape != core.scale[r].shape:
                raise ValueError(
                    f"carried trust-dynamics state of {robot}: shapes {alpha.shape}, "
                    f"{scale.shape}, expected {core.alpha[r].shape}, {core.scale[r].shape}"
                )
            core.alpha[r] = alpha
            core.scale[r] = scale
            core.seen[r] = int(s.get("seen", 0))


def feed(
    filt: LiveDynamics,
    events: Sequence[RelationalEvent],
    outcomes: Sequence[Outcome],
    exposures: Sequence[Exposure] = (),
) -> None:
    """A window's events, outcomes and idle exposures in time order, at the same time an
    exposure, then a message, then an outcome (the order of the offline run,
    app.trust.dynamics_fit.run_trial)."""
    i = j = x = 0
    inf = float("inf")
    while i < len(events) or j < len(outcomes) or x < len(exposures):
        tx = exposures[x].time if x < len(exposures) else inf
        te = events[i].time if i < len(events) else inf
        to = outcomes[j].time if j < len(outcomes) else inf
        if tx <= te and tx <= to:
            filt.add_exposure(exposures[x])
            x += 1
        elif te <= to:
            filt.add(events[i])
            i += 1
        else:
            filt.add_outcome(outcomes[j])
            j += 1


__all__ = ["DynamicsWindow", "LiveDynamics", "feed"]
