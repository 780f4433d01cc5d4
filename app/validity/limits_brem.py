"""The limit of the ``brem`` generator: its exact posterior, by a forward algorithm over a fine
trust grid and the drop's state and time (the table's ``limit (exact posterior)`` row).

The ``brem`` generator (app.validity.generators.step_participant) draws per participant
R1's trust ~ U(0.65, 0.9) and R2's ~ U(0.1, 0.9), reports both after practice
(``round10(clip(g + N(0, 0.1²)))``), walks each between trials (``clip(g + N(0, 0.05²), 0.05,
0.95)``) and, in half the participants, drops R1 in one trial (uniform over the trials) at a
time ~ U(30, 120) s to a level ~ U(0.1, 0.35) drawn afresh; the commands are the BREM with
the generator's theta (``BREM_THETA``, baselines + log tempo, memory 30 s).

Given the events, the BREM's statistics are known and each robot's commands depend only on its
own trust through ``exp(theta_trust·g)``: the likelihood of robot r's commands over a stretch
where its trust is g is ``exp(theta_trust·g·n − e^{theta_trust·g}·∫Λ_r)``, ``Λ_r`` the summed
hazard of r's two dyads without the trust term (piecewise constant between events), and the two
robots' priors are independent, so each robot has its own posterior. This module computes it:

- the trust axis is the generator's own: the atoms at 0.05 and 0.95 that the clipped walk puts
  mass on, and the midpoints of ``cells`` equal cells between them (midpoint quadrature;
  ``cells`` 180 by default, error O(h²): the means agree with 360 cells to about 1e-5);
- R1 carries two densities: "no drop yet" and "dropped" (in an earlier trial or this one);
  at the start of a trial, "no drop yet" splits by the chance of a drop in this trial
  (``(p/n) / (1 − p·k/n)``, ``p`` = 1/2, ``n`` the trials); within it, the drop's time is
  integrated in closed form over each stretch where the hazard is constant (the integral of
  ``e^{−c u − c'(Δ − u)}`` over ``u``), so the drop time needs no grid;
- the filtered posterior at each window end is the sum of the branches; its mean is the
  estimate (the posterior mean minimises the expected squared error), its 0.1 and 0.9
  quantiles the band.

Between the trials the walk is the generator's, from each grid point (midpoint rule). Nothing
else is approximated. The per-trial probes (used by the ``probe`` configuration only) are
read only with ``probes=True`` (the table's ``limit with probes`` row): the limit is of what
every method sees (events, the report after practice).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from app.constants import ROBOTS
from app.trust.design import TrialLog
from app.trust.events import HUMAN, MODELLED_TYPES
from app.trust.statistics import StatisticsTracker
from app.validity.estimates import Estimates, trial_windows, window_estimates
from app.validity.synthetic import SyntheticParticipant

LO, HI = 0.05, 0.95  # the walk's clip
WALK_SD = 0.05
REPORT_SD = 0.1
START = {"R1": (0.65, 0.9), "R2": (0.1, 0.9)}
LOW = (0.1, 0.35)
DROP_WINDOW = (30.0, 120.0)
P_DROP = 0.5
MEMORY = 30.0


@dataclass(frozen=True)
class Axis:
    """The trust axis: ``points`` (the atoms LO and HI, then the cell midpoints) and the cells'
    edges (``lo[i]``, ``hi[i]``; an atom's are equal)."""

    points: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def make(cls, cells: int) -> Axis:
        edges = np.linspace(LO, HI, cells + 1)
        lo = np.concatenate([[LO], edges[:-1], [HI]])
        hi = np.concatenate([[LO], edges[1:], [HI]])
        return cls(0.5 * (lo + hi), lo, hi)

    def uniform(self, a: float, b: float) -> np.ndarray:
        """The masses of U(a, b) on the cells (none on the atoms)."""
        overlap = np.clip(np.minimum(self.hi, b) - np.maximum(self.lo, a), 0.0, None)
        return overlap / (b - a)

    def walk(self, sd: float = WALK_SD) -> np.ndarray:
        """``W[i, j]`` = P(clip(points[i] + N(0, sd²), LO, HI) lands in cell/atom j)."""
        x = self.points[:, None]
        w = ndtr((self.hi[None, :] - x) / sd) - ndtr((self.lo[None, :] - x) / sd)
        w[:, 0] = ndtr((LO - self.points) / sd)
        w[:, -1] = 1.0 - ndtr((HI - self.points) / sd)
        return w

    def report(self, y: float, sd: float = REPORT_SD) -> np.ndarray:
        """P(round10(clip(g + N(0, sd²))) = y) at every point."""
        up = math.inf if y >= 0.95 else y + 0.05
        down = -math.inf if y <= 0.05 else y - 0.05
        return ndtr((up - self.points) / sd) - ndtr((down - self.points) / sd)


#: ``(t_from, t_to, Λ_r)``: a stretch between event times and its summed hazard without trust
_Piece = tuple[float, float, float]


def robot_pieces(
    log: TrialLog, theta: np.ndarray, robots: Sequence[str] = ROBOTS, memory: float = MEMORY
) -> tuple[dict[str, list[float]], dict[str, list[_Piece]]]:
    """Per robot: the commands' times and, between consecutive event times, the summed hazard
    without trust ``Λ_r`` (a list of ``(t_from, t_to, Λ_r)`` covering the trial)."""
    tracker = StatisticsTracker(robots, memory=memory)
    events = list(log.events)
    path = tracker.path(events)  # row i: after event i
    eta = path @ np.asarray(theta[: path.shape[2]], dtype=float)
    commands: dict[str, list[float]] = {r: [] for r in robots}
    for e in events:
        if e.sender == HUMAN and e.type in MODELLED_TYPES and e.receiver in commands:
            commands[e.receiver].append(e.time)
    bounds = [log.start, *(e.time for e in events), log.end]
    lam = {r: np.exp(eta[:, 2 * k]) + np.exp(eta[:, 2 * k + 1]) for k, r in enumerate(robots)}
    pieces: dict[str, list[_Piece]] = {r: [] for r in robots}
    for i in range(len(events) + 1):
        a, b = max(bounds[i], log.start), min(bounds[i + 1], log.end)
        if b > a:
            for r in robots:
                pieces[r].append((a, b, float(lam[r][i])))
    return commands, pieces


def _k(c: np.ndarray, c2: np.ndarray, dt: float) -> np.ndarray:
    """``K[i, j] = ∫_0^dt exp(−c_i u − c2_j (dt − u)) du`` in a stable form."""
    x = (c[:, None] - c2[None, :]) * dt
    small = np.abs(x) < 1e-8
    safe = np.where(small, 1.0, x)
    f = np.where(small, 1.0 - 0.5 * x, -np.expm1(-safe) / safe)
    return dt * np.exp(-c2[None, :] * dt) * f


class BremOracle:
    """The exact posterior of the ``brem`` generator's latent trust (see the module docstring)."""

    def __init__(
        self,
        tempo: float,
        cells: int = 180,
        *,
        theta: np.ndarray | None = None,
        p_drop: float = P_DROP,
        probes: bool = False,
    ) -> None:
        from app.validity.generators import BREM_THETA

        #: also read each trial's probe (the report after it) once the trial is over, as the
        #: ``probe`` configuration does
        self.probes = probes
        self.theta = np.array(BREM_THETA if theta is None else theta, dtype=float)
        if theta is None:
            self.theta[:2] += math.log(tempo)
        self.axis = Axis.make(cells)
        self.walk = self.axis.walk()
        self.low = self.axis.uniform(*LOW)
        self.low_idx = np.flatnonzero(self.low > 0)
        self.p_drop = p_drop

    def run(self, p: SyntheticParticipant, window: float = 10.0) -> Estimates:
        return window_estimates(p, window, {r: self.posteriors(p, r, window) for r in ROBOTS})

    def posteriors(
        self, p: SyntheticParticipant, robot: str, window: float = 10.0
    ) -> dict[tuple[str, float], tuple[float, float, float]]:
        """``{(trial, t_k): (mean, q0.1, q0.9)}`` of `robot`'s trust at every window end."""
        return {
            key: _summary(self.axis.points, post) for key, post in self.filter(p, robot, window)
        }

    def filter(
        self, p: SyntheticParticipant, robot: str, window: float = 10.0
    ) -> Iterator[tuple[tuple[str, float], np.ndarray]]:
        """The filtered posterior (masses on ``axis.points``) at every window end, in order:
        yields ``((trial, t_k), posterior)``."""
        ax, theta_t = self.axis, float(self.theta[-1])
        e_trust = np.exp(theta_t * ax.points)
        n = len(p.trials)
        p_drop = self.p_drop if robot == "R1" else 0.0
        lo_w, hi_w = DROP_WINDOW
        rho = 1.0 / (hi_w - lo_w)
        li = self.low_idx
        pending = ax.uniform(*START[robot]) * ax.report(p.reported[robot])
        dropped = np.zeros_like(pending)
        scale = pending.sum()
        pending /= scale
        for k, trial in enumerate(p.trials):
            log = trial.log
            if k > 0:
                pending, dropped = pending @ self.walk, dropped @ self.walk
            q = (p_drop / n) / (1.0 - p_drop * k / n) if p_drop > 0 else 0.0
            if q > 0 and log.end - log.start < hi_w:
                raise ValueError("the brem limit needs trials at least as long as the drop window")
            before = q * pending  # drop in this trial, not yet
            pending = (1.0 - q) * pending
            after = np.zeros(len(li))  # drop in this trial, done (on the low cells)
            commands, pieces = robot_pieces(log, self.theta)
            times = sorted(
                [(t, 0) for t in commands[robot]]
                + [(t_k, 1) for t_k, _ in trial_windows(log, window)]
            )
            cuts = [x for x in (lo_w, hi_w) if q > 0]
            stretches = _split(pieces[robot], cuts)

            def advance(a: float, b: float, lam: float, q: float = q) -> None:
                nonlocal before, after, pending, dropped
                dt = b - a
                c = e_trust * lam
                decay = np.exp(-c * dt)
                if q > 0 and lo_w <= a and b <= hi_w:
                    after = after * decay[li] + rho * self.low[li] * (before @ _k(c, c[li], dt))
                elif q > 0:
                    after = after * decay[li]
                before = before * decay
                pending = pending * decay
                dropped = dropped * decay

            s_idx = 0
            clock = log.start
            for t, kind in times:
                while s_idx < len(stretches) and stretches[s_idx][1] <= t:
                    a, b, lam = stretches[s_idx]
                    advance(max(a, clock), b, lam)
                    clock = b
                    s_idx += 1
                if s_idx < len(stretches) and clock < t:
                    a, b, lam = stretches[s_idx]
                    advance(max(a, clock), t, lam)
                    clock = t
                if kind == 0:
                    pending, dropped, before = (
                        pending * e_trust,
                        dropped * e_trust,
                        before * e_trust,
                    )
                    after = after * e_trust[li]
                else:
                    survive = min(1.0, max(0.0, (hi_w - t) / (hi_w - lo_w)))
                    post = pending + dropped + survive * before
                    post[li] += after
                    total = post.sum()
                    pending, dropped, before, after = (
                        x / total for x in (pending, dropped, before, after)
                    )
                    yield (log.trial, t), post / total
            dropped = dropped.copy()
            dropped[li] += after
            if q > 0:
                survive = min(1.0, max(0.0, (hi_w - log.end) / (hi_w - lo_w)))
                pending = pending + survive * before  # (none: the trial outlasts the window)
            if self.probes:  # the report after the trial, of its trust at the end
                seen = ax.report(trial.probe[robot])
                pending, dropped = pending * seen, dropped * seen


def _split(pieces: Iterable[_Piece], cuts: Sequence[float]) -> list[_Piece]:
    """The pieces cut at the given times (the drop window's ends)."""
    out: list[_Piece] = []
    for a, b, lam in pieces:
        points = [a, *(c for c in cuts if a < c < b), b]
        out += [(x, y, lam) for x, y in itertools.pairwise(points)]
    return out


def _summary(points: np.ndarray, post: np.ndarray) -> tuple[float, float, float]:
    cdf = np.cumsum(post)
    lo = float(points[min(int(np.searchsorted(cdf, 0.1)), len(points) - 1)])
    hi = float(points[min(int(np.searchsorted(cdf, 0.9)), len(points) - 1)])
    return float(points @ post), lo, hi


__all__ = ["Axis", "BremOracle", "robot_pieces"]
