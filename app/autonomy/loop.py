"""The per-window loop of a main-phase trial: live trust filter -> strategy -> autonomy/repair.

`AutonomyLoop` is pure (no server, no clock). For one trial it owns the trust core's
`TrustFilter` and the condition's `Strategy`; the caller feeds it the trial's relational events
and closes each window, and gets back per robot the filter's result, the window record (D_k,
PEM period) and the decision to apply (autonomy, repair) from the next tick on.

Carry-over between the trials of a condition goes through `LoopState`, a JSON-able snapshot
taken at the trial's end (each robot's last posterior and the PEM bookkeeping) and handed to the
next trial's loop: so a restarted server can rebuild any trial's loop from stored data alone.

Which filter. The protocol's ``trust.model`` names it: the paper's `TrustFilter`
(``li-zhang-2024``, the default) or the trust-dynamics model (``trust-dynamics``,
`app.autonomy.dynamics_live.LiveDynamics`, with the participant's grounded parameters as
``dynamics``), which also reads the outcomes the view showed (`add(events, outcomes)`,
app.autonomy.seen) and carries its whole state between a condition's trials (`LoopState.dynamics`).

Where the strategy's trust level comes from. By default it is the filter's (SPEC §4). A
`level_source(robot, t)` replaces it for the strategy (the filter still runs and its windows are
still stored): a simulated study drives the strategy from the synthetic participant's latent
trust (the strategy's ceiling) or from a constant (no inference) to tell what the inference adds.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from app.autonomy.dynamics_live import DynamicsWindow, LiveDynamics, feed
from app.autonomy.strategies import Decision, Strategy, WindowRecord, make_strategy
from app.constants import ROBOTS
from app.trust.events import RelationalEvent
from app.trust.filter import TrustFilter, WindowResult
from app.trust.outcomes import Exposure, Outcome
from app.trust.registry import DYNAMICS
from app.trust.risk import trust_level
from app.trust.settings import FilterSettings

#: a trust level for the strategy instead of the filter's: (robot, time in the trial) -> level
LevelSource = Callable[[str, float], float]


@dataclass(frozen=True)
class LoopState:
    """What the next trial of the condition inherits (JSON-able via to_dict/from_dict)."""

    trials: int = 0  # trials of the condition already played
    posterior: dict[str, list[float]] | None = None  # last posterior per robot
    detector: dict[str, dict[str, Any]] = field(default_factory=dict)  # per robot
    #: trust-dynamics: the filter's whole state per robot (app.autonomy.dynamics_live)
    dynamics: dict[str, dict[str, Any]] | None = None
    #: trust-dynamics: a probe answered after the previous trial, read as reports first
    reports: dict[str, float] | None = None
    #: trust-dynamics: the s of real time between the previous trial's end (for a condition's
    #: first trial: the report after practice) and this trial's creation, by the trial records
    #: (app.study.trials.carry_over); trust relaxes over it. None: not known (nothing happens)
    gap: float | None = None
    #: trust-dynamics: the s of real time between the report after practice (the end of the
    #: participant's last practice trial) and this trial's creation: a trial started fresh from
    #: that report (a condition's first, or any without carry-over) relaxes over it
    report_gap: float | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "trials": self.trials,
            "posterior": self.posterior,
            "detector": self.detector,
        }
        if self.dynamics is not None:
            out["dynamics"] = self.dynamics
        if self.reports is not None:
            out["reports"] = self.reports
        if self.gap is not None:
            out["gap"] = self.gap
        if self.report_gap is not None:
            out["report_gap"] = self.report_gap
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> LoopState:
        if not data:
            return cls()
        return cls(
            trials=int(data.get("trials", 0)),
            posterior=data.get("posterior"),
            detector=dict(data.get("detector") or {}),
            dynamics=data.get("dynamics"),
            reports=data.get("reports"),
            gap=None if data.get("gap") is None else float(data["gap"]),
            report_gap=None if data.get("report_gap") is None else float(data["report_gap"]),
        )


@dataclass(frozen=True)
class WindowOutcome:
    """One robot's closed window: the filter's result, the PEM record, the decision taken."""

    result: WindowResult | DynamicsWindow
    record: WindowRecord
    sourced: bool = False  # the strategy's level came from a level source, not the filter

    @property
    def decision(self) -> Decision:
        return self.record.decision

    def data(self) -> dict[str, Any]:
        """The extra columns stored with the window's posterior (trust_windows.data)."""
        r = self.record
        extra: dict[str, Any] = {"strategy_level": r.trust_level} if self.sourced else {}
        if isinstance(self.result, DynamicsWindow):
            extra["posterior21"] = [float(x) for x in self.result.posterior21]
        return {
            **extra,
            "trust_mean": self.result.trust_mean,
            "n_events": self.result.n_events,
            "derivative": r.derivative,
            "inflection": r.inflection,
            "period": r.period,
            "condition_window": r.condition_window,
            "autonomy": r.decision.autonomy,
            "repair": sorted(r.decision.repair),
        }


class AutonomyLoop:
    """The filter and strategy of one trial of one condition."""

    def __init__(
        self,
        *,
        strategy: str,
        theta: Mapping[str, float],
        reported: Mapping[str, float],
        trust_settings: FilterSettings,
        autonomy_settings: Any,
        state: LoopState | None = None,
        robots: Sequence[str] = ROBOTS,
        trial: str = "1",
        level_source: LevelSource | None = None,
        dynamics: Mapping[str, Any] | None = None,
    ) -> None:
        self.robots = tuple(robots)
        self.reported = {r: float(reported[r]) for r in self.robots}
        state = state or LoopState()
        ts = trust_settings
        self.carry_over = ts.carry_over
        # one trial per loop; carry-over goes through `state`
        self.filter: TrustFilter | LiveDynamics
        self.window_length = ts.window
        self.strategy: Strategy = make_strategy(
            strategy, self.robots, autonomy_settings, reported=self.reported
        )
        self.strategy.restore({"trials": state.trials, "detector": state.detector})
        window0: list[WindowResult] | list[DynamicsWindow]
        if ts.trust_model == DYNAMICS:  # the trust-dynamics model with these parameters
            from app.trust.dynamics import DynamicsParams

            params = DynamicsParams.from_dict(dynamics) if dynamics else DynamicsParams()
            self.filter = LiveDynamics(params, self.robots, memory=ts.memory)
            # the real time since the last information: the previous trial's end, or the report
            if self.carry_over and state.dynamics:  # the previous trial's whole state
                window0 = self.filter.start_trial(
                    trial,
                    0.0,
                    state=state.dynamics,
                    reports=state.reports,
                    gap=float(state.gap or 0.0),
                )
            else:
                window0 = self.filter.start_trial(
                    trial, 0.0, self.reported, gap=float(state.report_gap or 0.0)
                )
        else:
            self.filter = ts.make_filter(theta, self.robots, carry_over=False)
            carried = state.posterior if (self.carry_over and state.posterior) else None
            if carried is not None:  # carry-over: the previous trial's last posterior
                window0 = self.filter.start_trial(trial, 0.0, initial=carried)
            else:
                window0 = self.filter.start_trial(trial, 0.0, self.reported)
        self.window0 = {w.robot: w for w in window0}
        self.level_source = level_source
        if level_source is None:
            levels0 = {w.robot: w.trust_level for w in window0}
        else:
            levels0 = {r: float(level_source(r, 0.0)) for r in self.robots}
        self.start = self.strategy.begin_trial(levels0)
        self.outcomes: list[WindowOutcome] = []

    # -- carry-over ------------------------------------------------------------------------------
    def state(self) -> LoopState:
        """The snapshot the next trial of the condition starts from."""
        snap = self.strategy.snapshot()
        posterior = {r: [float(x) for x in self.filter.posterior(r)] for r in self.robots}
        dynamics = self.filter.state() if isinstance(self.filter, LiveDynamics) else None
        return LoopState(snap["trials"], posterior, dict(snap["detector"]), dynamics)

    # -- the loop ------------------------------------------------------------------------------
    def add(
        self,
        events: Iterable[RelationalEvent],
        outcomes: Iterable[Outcome] = (),
        exposures: Iterable[Exposure] = (),
    ) -> None:
        """A window's relational events and (trust-dynamics) the outcomes the view showed and
        the stretches it showed a robot idle, each in log order (the paper's model has no use
        for either)."""
        if isinstance(self.filter, LiveDynamics):
            feed(self.filter, list(events), list(outcomes), list(exposures))
            return
        for event in events:
            self.filter.add(event)

    def close_window(self, t_end: float, *, last: bool = False) -> list[WindowOutcome]:
        """Close the window ending at `t_end` (the trial's last one when `last`)."""
        results = self.filter.end_trial(t_end) if last else self.filter.end_window(t_end)
        out = []
        for result in results:
            duration = result.end - result.start
            level = result.trust_level
            if self.level_source is not None:
                level = float(self.level_source(result.robot, result.end))
            record = self.strategy.after_window(result.robot, level, duration)
            out.append(WindowOutcome(result, record, self.level_source is not None))
        self.outcomes.extend(out)
        return out

    def level(self, robot: str) -> float:
        return trust_level(self.filter.posterior(robot), self.filter.risk)


__all__ = ["AutonomyLoop", "LevelSource", "LoopState", "WindowOutcome"]
