"""Sufficient statistics of the relational event model (SPEC §3), kept incrementally.

For a dyad-type `d = (i, j, k)` after event `n` (time `t_n`), `mu(pattern)` is the summed weight
of the events `1 … n` that match the pattern and have time in `(t_n - W, t_n]`. The statistics
change only at events and hold until the next one. The tracker keeps the events of the current
memory window in one queue and a running sum per pattern, so adding an event costs amortised
O(1) whatever the length of the history.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence

import numpy as np

from app.trust.events import HUMAN, INQUIRE, INSTRUCT, MODELLED_TYPES, REFUSE, RelationalEvent

STATISTIC_NAMES: tuple[str, ...] = (
    "baseline_inquire",
    "baseline_instruct",
    "inertia",
    "reciprocity",
    "command",
    "trust",
)
N_STATISTICS = len(STATISTIC_NAMES)
TRUST_COLUMN = STATISTIC_NAMES.index("trust")
#: Statistics beyond the paper's, each optional (``StatisticsTracker(extra=...)``), in this order:
#: ``recency`` = 1 / (1 + t_n − tau_j), tau_j the time of the human's last inquiry to robot j
#: (0 before the first); ``refusal`` = mu((j, i, refuse)), the robot's recent refusals.
EXTRA_STATISTICS: tuple[str, ...] = ("recency", "refusal")

Dyad = tuple[str, str, str]


def dyads_for(robots: Sequence[str], human: str = HUMAN) -> list[Dyad]:
    """The risk set: `(human, robot, k)` for each robot, `k` in inquire, instruct (robot-major)."""
    return [(human, robot, kind) for robot in robots for kind in MODELLED_TYPES]


class StatisticsTracker:
    """Statistics of every dyad of the risk set, updated one event at a time.

    `memory` is `W` in seconds (`math.inf` for no window). Events must be added in log order
    (non-decreasing time); events of robots or actors outside the risk set are accepted and
    count wherever a pattern matches them.
    """

    def __init__(
        self,
        robots: Sequence[str],
        human: str = HUMAN,
        memory: float = 30.0,
        extra: Sequence[str] = (),
    ) -> None:
        if not memory > 0:
            raise ValueError(f"memory window must be positive, got {memory}")
        unknown = [x for x in extra if x not in EXTRA_STATISTICS]
        if unknown:
            raise ValueError(f"unknown statistic(s) {unknown}; known: {list(EXTRA_STATISTICS)}")
        # canonical order, so that names and columns agree whatever order was asked
        self.extra: tuple[str, ...] = tuple(x for x in EXTRA_STATISTICS if x in extra)
        self.robots: tuple[str, ...] = tuple(robots)
        self.human = human
        self.memory = float(memory)
        self.dyads: list[Dyad] = dyads_for(self.robots, human)
        n_robots = len(self.robots)
        self._robot_index = {robot: r for r, robot in enumerate(self.robots)}
        # counters: inertia per dyad (2 per robot), reciprocity per robot, command (one)
        # (with "refusal": one more per robot, the robot's refusals)
        self._refusal = "refusal" in self.extra
        self._n_counters = 3 * n_robots + 1 + (n_robots if self._refusal else 0)
        self._window: deque[tuple[float, tuple[int, ...], float]] = deque()
        self._sums = [0.0] * self._n_counters
        self._last_inquiry: list[float | None] = [None] * n_robots
        self.n_endogenous = N_STATISTICS - 1 + len(self.extra)
        self._endogenous = np.zeros((len(self.dyads), self.n_endogenous))
        self._endogenous[0::2, 0] = 1.0  # baseline_inquire
        self._endogenous[1::2, 1] = 1.0  # baseline_instruct
        self._stale = False  # _endogenous is filled from the sums only when read (cheap adds)
        self.last_time = -math.inf
        self.n_events = 0

    # -- counters --------------------------------------------------------------------------
    def _counters_of(self, event: RelationalEvent) -> tuple[int, ...]:
        n_robots = len(self.robots)
        hits: list[int] = []
        if event.sender == self.human:
            r = self._robot_index.get(event.receiver)
            if r is not None and event.type in MODELLED_TYPES:
                hits.append(2 * r + (event.type == INSTRUCT))
            if event.type == INSTRUCT:
                hits.append(3 * n_robots)
        elif event.receiver == self.human:
            r = self._robot_index.get(event.sender)
            if r is not None:
                hits.append(2 * n_robots + r)
                if self._refusal and event.type == REFUSE:
                    hits.append(3 * n_robots + 1 + r)
        return tuple(hits)

    def add(self, event: RelationalEvent) -> None:
        """Take event `n` into the history; the statistics become those after event `n`."""
        if event.time < self.last_time:
            raise ValueError(f"events must come in time order: {event.time} after {self.last_time}")
        self.last_time = event.time
        self.n_events += 1
        if event.sender == self.human and event.type == INQUIRE:
            r = self._robot_index.get(event.receiver)
            if r is not None:
                self._last_inquiry[r] = event.time
        counters = self._counters_of(event)
        if counters:
            self._window.append((event.time, counters, event.weight))
            for c in counters:
                self._sums[c] += event.weight
        horizon = event.time - self.memory
        window = self._window
        while window and window[0][0] <= horizon:
            _, old, weight = window.popleft()
            for c in old:
                self._sums[c] -= weight
        if not window:  # reset accumulated rounding whenever the window empties
            self._sums = [0.0] * self._n_counters
        self._stale = True

    def _refresh(self) -> None:
        self._stale = False
        n_robots = len(self.robots)
        sums = self._sums
        endo = self._endogenous
        command = sums[3 * n_robots]
        for r in range(n_robots):
            reciprocity = sums[2 * n_robots + r]
            for k in (0, 1):
                row = 2 * r + k
                endo[row, 2] = sums[row]
                endo[row, 3] = reciprocity
                endo[row, 4] = command
        if self.extra:
            for r in range(n_robots):
                for c, value in enumerate(self._extra_values(r), start=N_STATISTICS - 1):
                    endo[2 * r, c] = endo[2 * r + 1, c] = value

    def _extra_values(self, r: int) -> list[float]:
        out = []
        for name in self.extra:
            if name == "recency":
                tau = self._last_inquiry[r]
                out.append(0.0 if tau is None else 1.0 / (1.0 + self.last_time - tau))
            else:  # refusal
                out.append(self._sums[3 * len(self.robots) + 1 + r])
        return out

    def path(self, events: Sequence[RelationalEvent]) -> np.ndarray:
        """Statistics without trust along a whole trial, at once: shape (len(events) + 1, n_dyads, 5).

        Row 0 holds the statistics before the first event (baselines only), row ``n`` those after
        event ``n`` — what ``endogenous()`` would give after adding events ``1 … n`` to a fresh
        tracker with these settings. Windowed sums come from cumulative sums and a binary search
        (``(t_n - W, t_n]``), so the cost is O(N log N) with no Python work per statistic. This
        tracker's own state is not used or changed.
        """
        n = len(events)
        n_robots = len(self.robots)
        times = np.fromiter((e.time for e in events), dtype=float, count=n)
        if n > 1 and np.any(np.diff(times) < 0):
            raise ValueError("events must come in time order")
        weights = np.zeros((n, self._n_counters))
        for i, event in enumerate(events):
            for c in self._counters_of(event):
                weights[i, c] += event.weight
        cum = np.zeros((n + 1, self._n_counters))
        np.cumsum(weights, axis=0, out=cum[1:])
        first = np.searchsorted(times, times - self.memory, side="right")
        sums = cum[1:] - cum[first]
        out = np.zeros((n + 1, len(self.dyads), self.n_endogenous))
        out[:, 0::2, 0] = 1.0
        out[:, 1::2, 1] = 1.0
        for r in range(n_robots):
            for k in (0, 1):
                row = 2 * r + k
                out[1:, row, 2] = sums[:, row]
                out[1:, row, 3] = sums[:, 2 * n_robots + r]
                out[1:, row, 4] = sums[:, 3 * n_robots]
        for c, name in enumerate(self.extra, start=N_STATISTICS - 1):
            for r, robot in enumerate(self.robots):
                if name == "recency":
                    asked = np.array(
                        [
                            e.sender == self.human and e.receiver == robot and e.type == INQUIRE
                            for e in events
                        ],
                        dtype=bool,
                    )
                    last = np.where(asked, times, -np.inf)
                    last = np.maximum.accumulate(last) if n else last
                    value = np.where(np.isfinite(last), 1.0 / (1.0 + times - last), 0.0)
                else:
                    value = sums[:, 3 * n_robots + 1 + r]
                out[1:, 2 * r, c] = value
                out[1:, 2 * r + 1, c] = value
        return out

    # -- views -----------------------------------------------------------------------------
    def endogenous(self) -> np.ndarray:
        """A copy of the statistics without `trust`: shape (n_dyads, 5), in STATISTIC_NAMES order."""
        if self._stale:
            self._refresh()
        return self._endogenous.copy()

    def statistics(self, trust: Mapping[str, float]) -> np.ndarray:
        """All six statistics per dyad, shape (n_dyads, 6), with `trust[robot]` as `G(robot)`."""
        if self._stale:
            self._refresh()
        out = np.empty((len(self.dyads), self.n_endogenous + 1))
        out[:, : self.n_endogenous] = self._endogenous
        for row, (_, robot, _) in enumerate(self.dyads):
            out[row, -1] = trust[robot]
        return out

    def linear_predictors(self, theta_endogenous: Sequence[float]) -> list[float]:
        """``theta · S_d`` without the trust term, per dyad (plain floats, no numpy: fast).

        `theta_endogenous` holds the first five coefficients (STATISTIC_NAMES without trust).
        """
        b_inq, b_ins, t_inertia, t_recip, t_command = theta_endogenous[:5]
        n_robots = len(self.robots)
        sums = self._sums
        command = t_command * sums[3 * n_robots]
        out: list[float] = []
        for r in range(n_robots):
            shared = t_recip * sums[2 * n_robots + r] + command
            if self.extra:
                for coef, value in zip(theta_endogenous[5:], self._extra_values(r), strict=True):
                    shared += coef * value
            out.append(b_inq + t_inertia * sums[2 * r] + shared)
            out.append(b_ins + t_inertia * sums[2 * r + 1] + shared)
        return out

    def rates(self, theta: np.ndarray, trust: Mapping[str, float]) -> np.ndarray:
        """Hazard `lambda_d = exp(theta · S_d)` of every dyad under the current statistics."""
        return np.exp(self.statistics(trust) @ np.asarray(theta, dtype=float))


__all__ = [
    "EXTRA_STATISTICS",
    "INQUIRE",
    "INSTRUCT",
    "N_STATISTICS",
    "STATISTIC_NAMES",
    "TRUST_COLUMN",
    "Dyad",
    "StatisticsTracker",
    "dyads_for",
]
