"""Intervals and the (interval × dyad) design of the relational event model (SPEC §3).

A trial ``[start, end]`` with events at ``t_1 <= ... <= t_N`` (log order) is cut into the
intervals ``(start, t_1], (t_1, t_2], ..., (t_{N-1}, t_N]`` and the censored tail
``(t_N, end]``. Interval ``n`` carries the statistics after events ``1 … n−1`` (all zero on the
first); it ends with event ``n``, which is scored with those statistics. Equal times give
zero-length intervals (no exposure, the event still scored); an event at the trial start ends
the zero-length interval ``(start, start]`` and is scored with empty-history statistics.

The design keeps one row per (interval, dyad) of the risk set, interval-major, with the six
statistics of STATISTIC_NAMES, the exposure ``b − a`` and ``y`` = 1 on the dyad of the modelled
event that ends the interval. Rows with no exposure and no event contribute nothing and are
dropped. Then, with ``eta = X theta``,

    log L(theta) = sum(y * eta) - sum(exposure * exp(eta)),

which is a Poisson regression of ``y`` on ``X`` with offset ``log(exposure)``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from app.trust.events import HUMAN, MODELLED_TYPES, ROBOTS, RelationalEvent
from app.trust.model import DEFAULT_MODEL, ModelSpec
from app.trust.outcomes import Exposure, Outcome
from app.trust.statistics import STATISTIC_NAMES, StatisticsTracker


@dataclass(frozen=True)
class TrialLog:
    """One trial: its id, its span ``[start, end]`` and its events in log order.

    `outcomes` are what the participant's view showed the robots do that is not a message
    (app.trust.outcomes: a success, a failure), in time order; `exposures` the stretches the
    view showed a robot idle (app.trust.outcomes.Exposure), in time order. The paper's model
    ignores both.

    `started_at` and `ended_at` are when the trial began and ended in real time, in seconds on
    one clock for all of a person's trials (a study's trial records' timestamps; None: not
    known): the trust-dynamics model relaxes trust over the time between a person's trials
    (``gap_between``). The game times above are the trial's own.
    """

    trial: str
    start: float
    end: float
    events: tuple[RelationalEvent, ...] = ()
    outcomes: tuple[Outcome, ...] = ()
    exposures: tuple[Exposure, ...] = ()
    started_at: float | None = None
    ended_at: float | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.start) and np.isfinite(self.end)):
            raise ValueError(f"trial {self.trial}: start and end must be finite")
        if self.end < self.start:
            raise ValueError(f"trial {self.trial}: end {self.end} before start {self.start}")
        if (
            self.started_at is not None
            and self.ended_at is not None
            and not self.started_at <= self.ended_at
        ):
            raise ValueError(
                f"trial {self.trial}: ended at {self.ended_at} before it started "
                f"({self.started_at})"
            )
        last = self.start
        for n, e in enumerate(self.events, start=1):
            if e.time < last:
                where = "the trial start" if last == self.start else f"event {n - 1}"
                raise ValueError(
                    f"trial {self.trial}: event {n} at {e.time} is before {where} ({last})"
                )
            last = e.time
        if self.events and self.events[-1].time > self.end:
            raise ValueError(
                f"trial {self.trial}: event at {self.events[-1].time} after the trial end {self.end}"
            )
        times = [o.time for o in self.outcomes]
        if times != sorted(times) or (
            times and not self.start <= times[0] <= times[-1] <= self.end
        ):
            raise ValueError(f"trial {self.trial}: outcomes must be in time order within the trial")
        times = [x.time for x in self.exposures]
        if times != sorted(times) or (
            times and not self.start <= times[0] <= times[-1] <= self.end
        ):
            raise ValueError(
                f"trial {self.trial}: exposures must be in time order within the trial"
            )


def gap_between(previous_end: float | None, trial: TrialLog) -> float:
    """Seconds of real time from `previous_end` (the end of the person's previous trial, or
    when the report read before this trial was given) to `trial`'s start: 0 when either is not
    known. A clock that runs backwards is refused."""
    if previous_end is None or trial.started_at is None:
        return 0.0
    gap = float(trial.started_at) - float(previous_end)
    if not np.isfinite(gap) or gap < -1e-6:
        raise ValueError(
            f"trial {trial.trial} starts at {trial.started_at}, before {previous_end}, "
            "the end of what came before it"
        )
    return max(gap, 0.0)


def robots_of(trials: Iterable[TrialLog], human: str = HUMAN) -> tuple[str, ...]:
    """Every actor other than the human that appears in the trials, sorted."""
    actors = {a for t in trials for e in t.events for a in (e.sender, e.receiver)}
    actors.discard(human)
    return tuple(sorted(actors))


def risk_set(
    trials: Iterable[TrialLog],
    human: str = HUMAN,
    named: Iterable[str] | None = None,
    *,
    team: Sequence[str] = ROBOTS,
) -> tuple[str, ...]:
    """The robots of the risk set (SPEC §2), sorted: who the filter and the fit score.

    `named` (e.g. the robots of a trust file) joins the robots that appear in the events. With
    nothing named, a log whose robots are all of the SPEC team (R1, R2) gets the whole team, so
    that a robot without a single event still has its dyads at risk (its silence is evidence);
    a log with other robot names gets exactly those.
    """
    trials = list(trials)
    seen = set(robots_of(trials, human))
    if named is not None:
        extra = set(named)
        extra.discard(human)
        return tuple(sorted(seen | extra))
    if seen <= set(team):
        return tuple(sorted(set(team) - {human}))
    return tuple(sorted(seen))


def check_robots(
    trials: Iterable[TrialLog], robots: Sequence[str], human: str = HUMAN
) -> tuple[str, ...]:
    """`robots` as a risk set: non-empty, no duplicates, not the human, every event's robot in it."""
    robots = tuple(robots)
    if not robots:
        raise ValueError("the risk set needs at least one robot")
    if len(set(robots)) != len(robots):
        raise ValueError(f"robots named twice: {', '.join(robots)}")
    if human in robots:
        raise ValueError(f"{human!r} is the human, not a robot")
    missing = sorted(set(robots_of(trials, human)) - set(robots))
    if missing:
        raise ValueError(
            f"the events name robot(s) {', '.join(missing)} that are not in the risk set "
            f"({', '.join(robots)})"
        )
    return robots


def modelled_dyad(event: RelationalEvent, tracker: StatisticsTracker) -> int:
    """Row of `event`'s dyad in ``tracker.dyads``, or −1 if it is not a modelled event."""
    if event.sender != tracker.human or event.type not in MODELLED_TYPES:
        return -1
    r = tracker._robot_index.get(event.receiver)
    if r is None:
        return -1
    return 2 * r + (event.type == MODELLED_TYPES[1])


@dataclass
class Design:
    """The (interval × dyad) rows of a set of trials; see the module docstring."""

    X: np.ndarray
    exposure: np.ndarray
    y: np.ndarray
    row_trial: np.ndarray
    trials: tuple[str, ...]
    robots: tuple[str, ...]
    trust: dict[str, dict[str, float]]
    n_events: int
    names: tuple[str, ...] = field(default=STATISTIC_NAMES)

    def __post_init__(self) -> None:
        self._event_sum = self.y @ self.X

    @property
    def event_sum(self) -> np.ndarray:
        """Sum over modelled events of their statistics rows (the first term of the score)."""
        return self._event_sum

    def poisson_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(X, y, exposure) restricted to rows with positive exposure, for a Poisson GLM."""
        keep = self.exposure > 0
        return self.X[keep], self.y[keep], self.exposure[keep]


def build_design(
    trials: Sequence[TrialLog],
    trust: Mapping[str, Mapping[str, float]],
    *,
    robots: Sequence[str] | None = None,
    human: str = HUMAN,
    memory: float = 30.0,
    model: ModelSpec = DEFAULT_MODEL,
) -> Design:
    """The design of `trials`, with ``trust[trial][robot]`` as ``G(robot)`` in each trial.

    `robots` defaults to every non-human actor in the trials. The statistics come from
    ``StatisticsTracker.path`` per trial (memory window `memory`); `model` chooses the
    columns (app.trust.model: the paper's six, or type-specific trust and extra statistics).
    Raises ValueError when a trial or robot has no trust.
    """
    robots = tuple(robots) if robots is not None else robots_of(trials, human)
    if not robots:
        raise ValueError("no robots: the events name no actor other than the human")
    n_dyads = 2 * len(robots)
    n_columns = len(model.names)
    n_endo = len(model.endogenous)
    blocks_x, blocks_e, blocks_y, blocks_t = [], [], [], []
    n_events = 0
    trust_used: dict[str, dict[str, float]] = {}
    for code, trial in enumerate(trials):
        try:
            g = {r: float(trust[trial.trial][r]) for r in robots}
        except KeyError as exc:
            raise ValueError(f"no reported trust for trial {trial.trial}, robot {exc}") from None
        trust_used[trial.trial] = g
        tracker = StatisticsTracker(robots, human=human, memory=memory, extra=model.statistics)
        n_int = len(trial.events) + 1
        endo = tracker.path(trial.events)  # statistics in force on each interval
        times = np.fromiter((e.time for e in trial.events), dtype=float, count=n_int - 1)
        durations = np.diff(np.concatenate(([trial.start], times, [trial.end])))
        y = np.zeros((n_int, n_dyads))
        for n, event in enumerate(trial.events):
            d = modelled_dyad(event, tracker)
            if d >= 0:
                y[n, d] = 1.0
                n_events += 1
        x: np.ndarray = np.empty((n_int, n_dyads, n_columns))
        x[:, :, :n_endo] = endo
        if model.typed:  # trust_inquire on the inquire dyads, trust_instruct on the instruct ones
            g_rows = np.array([g[r] for r in robots for _ in MODELLED_TYPES])
            x[:, :, n_endo] = np.where(np.arange(n_dyads) % 2 == 0, g_rows, 0.0)
            x[:, :, n_endo + 1] = np.where(np.arange(n_dyads) % 2 == 1, g_rows, 0.0)
        else:
            x[:, :, n_endo] = [g[r] for r in robots for _ in MODELLED_TYPES]
        x = x.reshape(-1, n_columns)
        e = np.repeat(durations, n_dyads)
        yy = y.reshape(-1)
        keep = (e > 0) | (yy > 0)
        blocks_x.append(x[keep])
        blocks_e.append(e[keep])
        blocks_y.append(yy[keep])
        blocks_t.append(np.full(int(keep.sum()), code, dtype=np.int64))
    if not blocks_x:
        blocks_x, blocks_e, blocks_y = [np.empty((0, n_columns))], [np.empty(0)], [np.empty(0)]
        blocks_t = [np.empty(0, dtype=np.int64)]
    return Design(
        X=np.concatenate(blocks_x),
        exposure=np.concatenate(blocks_e),
        y=np.concatenate(blocks_y),
        row_trial=np.concatenate(blocks_t),
        trials=tuple(t.trial for t in trials),
        robots=robots,
        trust=trust_used,
        n_events=n_events,
        names=model.names,
    )


__all__ = [
    "Design",
    "TrialLog",
    "build_design",
    "check_robots",
    "gap_between",
    "modelled_dyad",
    "risk_set",
    "robots_of",
]
