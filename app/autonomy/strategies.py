"""The two shared-autonomy strategies of the study (SPEC §4), fed one filter window at a time.

Both are pure: they receive each window's trust level per robot (what the live filter computed
for the window that just ended) and return, per robot, the autonomy and the repair strategies to
put in force from then on, plus the record of the window (its D_k and PEM period) for the data.

Timing. The level `L_k` of window `k` is known only when window `k` ends, so a decision made
then governs window `k + 1`:

- autonomy in window `k + 1` is `clip(L_k)` (trust-preserved) — before the first window it is
  `clip(L_0)`, `L_0` the level of `pi_0` (or, with carry-over, the autonomy the previous
  trial ended with);
- a window is *revolutionary* when it is one of the first `initial_windows` windows of the
  robot's first trial in the condition, when `D_k < threshold` (an inflection, seen at its end),
  or when it is among the `extension_windows` windows after the last inflection. Repair is on
  during every revolutionary window that can be known in advance: the initial windows from the
  trial's first tick, and the extension windows from the end of the inflection window. The
  inflection window itself is recorded as revolutionary (the drop happened in it) but its repair
  starts when it is detected, at its end.

The extension counts windows, across the trials of the condition (the filter carries over).

What a repair may reveal. Two repairs put the hidden gas leak before the participant
(`REVEALING`): *show critical states* (the gas building and density on the map) and *seek
confirmation* (a reply naming the gas building and density). With `startup_reveal` False they
are withheld in the start-up windows (a revolutionary window only because it is one of the
first `initial_windows`), so the start-up period repairs without telling where the gas is; after
a detected drop every enabled repair is deployed.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, TypedDict, get_args

Period = Literal["evolutionary", "revolutionary"]
EVOLUTIONARY: Period = "evolutionary"
REVOLUTIONARY: Period = "revolutionary"

#: the strategies a protocol condition may name
StrategyName = Literal["baseline", "trust_preserved", "fixed_repair"]
STRATEGY_NAMES: tuple[str, ...] = get_args(StrategyName)

#: the repairs that show the participant the hidden gas leak (its building and density)
REVEALING: frozenset[str] = frozenset({"show_critical_states", "seek_confirmation"})


class ConditionSnapshot(TypedDict):
    """A strategy's state at the end of a trial: the condition's trials so far and each
    robot's PEM detector (``PEMDetector.snapshot()``)."""

    trials: int
    detector: dict[str, dict[str, int]]


class _RepairChoice(Protocol):
    def enabled(self) -> frozenset[str]: ...


class _RevealChoice(Protocol):
    @property
    def startup(self) -> bool: ...


class AutonomySettingsLike(Protocol):
    """What a strategy reads of a protocol's `AutonomySettings` (the study layer's model, which
    this layer may not import)."""

    @property
    def autonomy_min(self) -> float: ...
    @property
    def autonomy_max(self) -> float: ...
    @property
    def pem_threshold(self) -> float: ...
    @property
    def initial_windows(self) -> int: ...
    @property
    def extension_windows(self) -> int: ...
    @property
    def repair(self) -> _RepairChoice: ...
    @property
    def reveal(self) -> _RevealChoice: ...


@dataclass(frozen=True, slots=True)
class StrategyDefaults:
    """The paper's values of the strategies' settings (the protocol's defaults are these)."""

    autonomy_min: float = 0.1
    autonomy_max: float = 0.9
    pem_threshold: float = -0.01  # D_k per second
    initial_windows: int = 3
    extension_windows: int = 3


DEFAULTS = StrategyDefaults()


def clip(
    level: float, low: float = DEFAULTS.autonomy_min, high: float = DEFAULTS.autonomy_max
) -> float:
    """`level` clipped to [low, high]."""
    return min(max(float(level), low), high)


@dataclass(frozen=True, slots=True)
class Decision:
    """What a robot does from now on: its autonomy and its active repair strategies."""

    autonomy: float
    repair: frozenset[str] = frozenset()


@dataclass(frozen=True, slots=True)
class WindowRecord:
    """One robot's window as stored: level, D_k, PEM period and the decision taken at its end."""

    robot: str
    trial_window: int  # 1-based window of the trial
    condition_window: int  # 1-based window counted over the condition's trials
    trust_level: float
    derivative: float  # D_k = (L_k - L_{k-1}) / T, per second
    inflection: bool
    period: Period
    decision: Decision


class PEMDetector:
    """Punctuated-equilibrium detection on one robot's trust-level series (SPEC §4).

    `begin_trial(level0, first)` at the start of each trial of the condition, with the level of
    the posterior the filter starts from; then `window(level, duration)` at each window's end.
    """

    def __init__(
        self,
        *,
        threshold: float = DEFAULTS.pem_threshold,
        initial_windows: int = DEFAULTS.initial_windows,
        extension_windows: int = DEFAULTS.extension_windows,
    ) -> None:
        if not threshold < 0:
            raise ValueError(f"the PEM threshold must be negative, got {threshold}")
        if initial_windows < 0 or extension_windows < 0:
            raise ValueError("window counts must be non-negative")
        self.threshold = float(threshold)
        self.initial_windows = int(initial_windows)
        self.extension_windows = int(extension_windows)
        self._previous: float | None = None
        self._trial_window = 0
        self._first = False
        self._extension_left = 0  # windows still revolutionary after the last inflection
        self.condition_window = 0

    def snapshot(self) -> dict[str, int]:
        """What carries over to the condition's next trial."""
        return {"extension_left": self._extension_left, "condition_window": self.condition_window}

    def restore(self, data: Mapping[str, int]) -> None:
        self._extension_left = int(data.get("extension_left", 0))
        self.condition_window = int(data.get("condition_window", 0))

    def begin_trial(self, level0: float, *, first: bool) -> None:
        self._previous = float(level0)
        self._trial_window = 0
        self._first = first

    @property
    def trial_window(self) -> int:
        return self._trial_window

    def _initial(self, trial_window: int) -> bool:
        return self._first and 1 <= trial_window <= self.initial_windows

    def revolutionary_next(self) -> bool:
        """Whether the window about to be played is known to be revolutionary now."""
        return self._initial(self._trial_window + 1) or self._extension_left > 0

    def startup_only_next(self) -> bool:
        """Whether the window about to be played is revolutionary only as a start-up window."""
        return self._initial(self._trial_window + 1) and self._extension_left == 0

    def window(self, level: float, duration: float) -> tuple[float, bool, Period]:
        """Take window k's level; returns (D_k, inflection, the period of window k)."""
        if self._previous is None:
            raise RuntimeError("begin_trial must be called before the first window")
        if not duration > 0:
            raise ValueError(f"a window has a positive duration, got {duration}")
        self._trial_window += 1
        self.condition_window += 1
        derivative = (float(level) - self._previous) / float(duration)
        self._previous = float(level)
        inflection = derivative < self.threshold
        in_extension = self._extension_left > 0
        if in_extension:
            self._extension_left -= 1
        if inflection:
            self._extension_left = self.extension_windows
        revolutionary = inflection or in_extension or self._initial(self._trial_window)
        return derivative, inflection, REVOLUTIONARY if revolutionary else EVOLUTIONARY


@dataclass
class _RobotState:
    detector: PEMDetector
    decision: Decision
    records: list[WindowRecord] = field(default_factory=list)


class Strategy:
    """Common interface: per condition, per robot; `begin_trial` then `after_window` per window."""

    name: str = ""

    def __init__(
        self,
        robots: Iterable[str],
        *,
        autonomy_min: float = DEFAULTS.autonomy_min,
        autonomy_max: float = DEFAULTS.autonomy_max,
        threshold: float = DEFAULTS.pem_threshold,
        initial_windows: int = DEFAULTS.initial_windows,
        extension_windows: int = DEFAULTS.extension_windows,
        repair: Iterable[str] = (),
        startup_reveal: bool = True,
    ) -> None:
        self.robots = tuple(robots)
        self.low, self.high = float(autonomy_min), float(autonomy_max)
        if self.low > self.high:
            raise ValueError(f"autonomy_min {self.low} exceeds autonomy_max {self.high}")
        self.repair = frozenset(repair)
        #: the repairs of a start-up window (without the revealing ones unless startup_reveal)
        self.startup_repair = self.repair if startup_reveal else self.repair - REVEALING
        self._trials = 0
        self._state = {
            r: _RobotState(
                PEMDetector(
                    threshold=threshold,
                    initial_windows=initial_windows,
                    extension_windows=extension_windows,
                ),
                Decision(self.high),
            )
            for r in self.robots
        }

    @classmethod
    def from_settings(
        cls, robots: Iterable[str], settings: AutonomySettingsLike, **kwargs: Any
    ) -> Strategy:
        """Build from an `app.study.protocol.AutonomySettings`."""
        return cls(
            robots,
            autonomy_min=settings.autonomy_min,
            autonomy_max=settings.autonomy_max,
            threshold=settings.pem_threshold,
            initial_windows=settings.initial_windows,
            extension_windows=settings.extension_windows,
            repair=settings.repair.enabled(),
            startup_reveal=settings.reveal.startup,
            **kwargs,
        )

    @property
    def trials(self) -> int:
        return self._trials

    def snapshot(self) -> ConditionSnapshot:
        """The condition's state after this trial (for the next trial, JSON-able)."""
        return {
            "trials": self._trials,
            "detector": {r: s.detector.snapshot() for r, s in self._state.items()},
        }

    def restore(self, data: Mapping[str, Any]) -> None:
        """Continue a condition: `data` is a `snapshot()` of its previous trial."""
        self._trials = int(data.get("trials", 0))
        detectors: Mapping[str, Mapping[str, int]] = data.get("detector") or {}
        for robot, det in detectors.items():
            if robot in self._state:
                self._state[robot].detector.restore(det)

    def decision(self, robot: str) -> Decision:
        return self._state[robot].decision

    def decisions(self) -> dict[str, Decision]:
        return {r: s.decision for r, s in self._state.items()}

    def _repair_for(self, detector: PEMDetector) -> frozenset[str]:
        """The repairs of the window about to be played (none outside a revolutionary one)."""
        if not detector.revolutionary_next():
            return frozenset()
        return self.startup_repair if detector.startup_only_next() else self.repair

    def records(self, robot: str) -> list[WindowRecord]:
        return list(self._state[robot].records)

    def begin_trial(self, levels0: Mapping[str, float]) -> dict[str, Decision]:
        """A trial of the condition starts; `levels0` the level of each robot's starting posterior."""
        first = self._trials == 0
        self._trials += 1
        for r, s in self._state.items():
            s.detector.begin_trial(levels0[r], first=first)
            s.decision = self._start_decision(r, float(levels0[r]), first)
        return self.decisions()

    def after_window(self, robot: str, level: float, duration: float) -> WindowRecord:
        """Window k of `robot` ended with trust level `level`; decide for window k + 1."""
        s = self._state[robot]
        derivative, inflection, period = s.detector.window(level, duration)
        s.decision = self._next_decision(robot, float(level), s.detector)
        record = WindowRecord(
            robot=robot,
            trial_window=s.detector.trial_window,
            condition_window=s.detector.condition_window,
            trust_level=float(level),
            derivative=derivative,
            inflection=inflection,
            period=period,
            decision=s.decision,
        )
        s.records.append(record)
        return record

    # -- the strategy proper -------------------------------------------------------------------
    def _start_decision(self, robot: str, level0: float, first: bool) -> Decision:
        raise NotImplementedError

    def _next_decision(self, robot: str, level: float, detector: PEMDetector) -> Decision:
        raise NotImplementedError


class BaselineSA(Strategy):
    """Autonomy fixed at the trust reported after practice, clipped; never any repair.

    The filter still runs (and PEM periods are still recorded, for comparison), but nothing
    acts on them.
    """

    name = "baseline"

    def __init__(
        self, robots: Iterable[str], *, reported: Mapping[str, float], **kwargs: Any
    ) -> None:
        kwargs.pop("repair", None)
        super().__init__(robots, **kwargs)
        missing = [r for r in self.robots if r not in reported]
        if missing:
            raise ValueError(f"reported trust is missing for {missing}")
        self._fixed = {r: Decision(clip(reported[r], self.low, self.high)) for r in self.robots}
        for r, s in self._state.items():
            s.decision = self._fixed[r]

    def _start_decision(self, robot: str, level0: float, first: bool) -> Decision:
        return self._fixed[robot]

    def _next_decision(self, robot: str, level: float, detector: PEMDetector) -> Decision:
        return self._fixed[robot]


class TrustPreservedSA(Strategy):
    """Autonomy follows the trust level, clipped; repair during revolutionary periods."""

    name = "trust_preserved"

    def _start_decision(self, robot: str, level0: float, first: bool) -> Decision:
        detector = self._state[robot].detector
        return Decision(clip(level0, self.low, self.high), self._repair_for(detector))

    def _next_decision(self, robot: str, level: float, detector: PEMDetector) -> Decision:
        return Decision(clip(level, self.low, self.high), self._repair_for(detector))


class FixedRepairSA(Strategy):
    """An ablation: autonomy fixed as in Baseline SA, repair as in Trust-preserved SA.

    With Baseline SA (fixed, no repair), Trust-preserved SA (adapted, repair) and
    Trust-preserved SA without repair strategies (adapted, none) it makes the 2 x 2 of
    autonomy adaptation and repair (study_protocols/ablation-2x2.yaml).
    """

    name = "fixed_repair"

    def __init__(
        self, robots: Iterable[str], *, reported: Mapping[str, float], **kwargs: Any
    ) -> None:
        super().__init__(robots, **kwargs)
        missing = [r for r in self.robots if r not in reported]
        if missing:
            raise ValueError(f"reported trust is missing for {missing}")
        self._fixed = {r: clip(reported[r], self.low, self.high) for r in self.robots}
        for r, s in self._state.items():
            s.decision = Decision(self._fixed[r])

    def _start_decision(self, robot: str, level0: float, first: bool) -> Decision:
        return Decision(self._fixed[robot], self._repair_for(self._state[robot].detector))

    def _next_decision(self, robot: str, level: float, detector: PEMDetector) -> Decision:
        return Decision(self._fixed[robot], self._repair_for(detector))


def make_strategy(
    strategy: str,
    robots: Iterable[str],
    settings: AutonomySettingsLike,
    *,
    reported: Mapping[str, float],
) -> Strategy:
    """The strategy named in a protocol condition, from its `AutonomySettings`."""
    if strategy == "baseline":
        return BaselineSA.from_settings(robots, settings, reported=reported)
    if strategy == "trust_preserved":
        return TrustPreservedSA.from_settings(robots, settings)
    if strategy == "fixed_repair":
        return FixedRepairSA.from_settings(robots, settings, reported=reported)
    raise ValueError(f"unknown strategy {strategy!r}")


__all__ = [
    "DEFAULTS",
    "EVOLUTIONARY",
    "REVEALING",
    "REVOLUTIONARY",
    "STRATEGY_NAMES",
    "AutonomySettingsLike",
    "BaselineSA",
    "ConditionSnapshot",
    "Decision",
    "FixedRepairSA",
    "PEMDetector",
    "Strategy",
    "StrategyDefaults",
    "StrategyName",
    "TrustPreservedSA",
    "WindowRecord",
    "clip",
    "make_strategy",
]
