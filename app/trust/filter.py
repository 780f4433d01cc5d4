"""The online Bayesian trust filter (SPEC §3, online inference), live or over a whole log.

Per robot ``j`` a discrete posterior over the grid ``g = 0, 0.1, ..., 1``. A trial is cut into
windows ``(t_{k-1}, t_k]``, ``t_k = start + k T``, the last one ending at the trial end; an
event at ``t_k`` belongs to window ``k`` (an event at the trial start to window 1). In window
``k``:

    predict  pi^-(g) = (1 - eps) pi_{k-1}(g) + eps / 11
    update   pi_k(g) ∝ f_k(g) pi^-(g),
    log f_k(g) = sum_{n in window, d_n of j} (eta_{d_n} + theta_trust g)
                 - sum_{intervals (a, b] in window} (b - a) sum_{d of j} exp(eta_d + theta_trust g)

where ``eta_d`` is ``theta · S_d`` without the trust term, from the actual history. Because
trust enters every dyad of robot ``j`` as the same additive term, the window needs only three
numbers per robot: its modelled events ``N``, their summed ``eta`` and the integrated hazard
``Lambda = sum (b - a) sum_d exp(eta_d)``; then ``log f_k(g) = H + N θ_t g − Λ exp(θ_t g)``.
The update runs in log space over all robots and grid points at once.

Over whole logs: ``app.trust.offline.run_filter``; the prior and the probe: ``app.trust.priors``.
Live use (the server): create a ``TrustFilter``, call ``start_trial`` at each trial start, ``add``
every relational event (robot replies too) as it is logged, ``end_window(t_k)`` at each window
boundary and ``end_trial(end)`` at the trial end; each returns one ``WindowResult`` per robot.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from app.constants import ROBOTS
from app.trust.design import modelled_dyad
from app.trust.errors import NumericalError
from app.trust.events import HUMAN, RelationalEvent, check_window_end
from app.trust.fit import theta_vector
from app.trust.model import DEFAULT_MODEL, ModelSpec
from app.trust.options import DRIFT_MODELS
from app.trust.priors import PRIOR_SD, PRIORS, PROBE_SD, prior_distribution
from app.trust.risk import GRID, RiskMeasure, parse_risk, trust_level
from app.trust.statistics import StatisticsTracker

#: Drift models of the predict step (DRIFT_MODELS): the paper's mixing with the uniform law, or a
#: mixture of a slow Gaussian drift (sd DRIFT_SD per window) and a sudden change (eps, to the
#: uniform law).
DRIFT_SD = 0.05


@dataclass(slots=True)
class WindowResult:
    """The filter's output for one robot after window `window` (0 = the prior, at the start)."""

    trial: str
    window: int
    start: float
    end: float
    robot: str
    posterior: np.ndarray
    trust_level: float
    trust_mean: float
    n_events: int
    log_likelihood: np.ndarray


class TrustFilter:
    """The per-robot grid filter, fed one event at a time.

    `theta` is a mapping by statistic name or a vector in STATISTIC_NAMES order (what
    ``sartrust fit`` prints under "theta"). `drift` is eps, `prior` "uniform" or "reported"
    (then ``start_trial`` needs `g0`), `risk` the trust-level measure (app.trust.risk), and
    with `carry_over` each trial after the first starts from the previous trial's last
    posterior.
    """

    def __init__(
        self,
        theta: Mapping[str, float] | Sequence[float] | np.ndarray,
        robots: Sequence[str] = ROBOTS,
        *,
        human: str = HUMAN,
        memory: float = 30.0,
        drift: float = 0.02,
        prior: str = "uniform",
        risk: str | RiskMeasure = "mean",
        carry_over: bool = False,
        prior_sd: float = PRIOR_SD,
        model: ModelSpec = DEFAULT_MODEL,
        drift_model: str = "uniform",
        drift_sd: float = DRIFT_SD,
        probe_sd: float = PROBE_SD,
    ) -> None:
        if not 0.0 <= drift <= 1.0:
            raise ValueError(f"drift must be in [0, 1], got {drift}")
        if prior not in PRIORS:
            raise ValueError(f"prior must be one of {PRIORS}, got {prior!r}")
        if drift_model not in DRIFT_MODELS:
            raise ValueError(f"drift model must be one of {DRIFT_MODELS}, got {drift_model!r}")
        if not drift_sd > 0 or not probe_sd > 0:
            raise ValueError("drift_sd and probe_sd must be positive")
        self.model = model
        self.theta = theta_vector(theta) if model.is_default else model.theta_vector(theta)
        self.drift_model = drift_model
        self.drift_sd = float(drift_sd)
        self.probe_sd = float(probe_sd)
        self.robots = tuple(robots)
        self.human = human
        self.memory = float(memory)
        self.drift = float(drift)
        self.prior = prior
        self.risk = parse_risk(risk)
        self.carry_over = carry_over
        self.prior_sd = prior_sd
        self.grid = GRID
        n = len(self.robots)
        n_endo = len(model.endogenous)
        self._theta_endo = self.theta[:n_endo].copy()
        self._typed = model.typed
        if self._typed:  # log f = H + g (N_i th_i + N_s th_s) - L_i e^(th_i g) - L_s e^(th_s g)
            tg_i = self.theta[n_endo] * self.grid
            tg_s = self.theta[n_endo + 1] * self.grid
            self._basis = np.vstack([np.ones_like(tg_i), tg_i, tg_s, -np.exp(tg_i), -np.exp(tg_s)])
        else:
            self._tg = self.theta[n_endo] * self.grid  # theta_trust * g
            self._etg = np.exp(self._tg)
            self._basis = np.vstack([np.ones_like(self._tg), self._tg, -self._etg])
        if drift_model == "mixture":  # slow drift: a Gaussian step of sd drift_sd, mass kept
            diff = self.grid[:, None] - self.grid[None, :]
            kernel = np.exp(-(diff**2) / (2.0 * self.drift_sd**2))
            self._kernel = kernel / kernel.sum(axis=0, keepdims=True)  # column j: from g_j
        self._log_keep = math.log1p(-self.drift) if self.drift < 1 else -math.inf
        self._log_mix = math.log(self.drift / len(self.grid)) if self.drift > 0 else -math.inf
        self._log_pi: np.ndarray | None = None  # (n_robots, 11)
        self._tracker: StatisticsTracker | None = None
        self.trial: str | None = None
        self._n_window = 0
        self._window_start = 0.0
        self._last = 0.0
        self._theta_endo_list = [float(x) for x in self._theta_endo]
        # per-window accumulators as plain lists: add() must stay cheap (no numpy per event)
        self._count = [0] * n
        self._eta_sum = [0.0] * n
        self._cum = [0.0] * n
        self._eta = [0.0] * (2 * n)
        self._haz = [0.0] * n
        self._open = False

    # -- trial life cycle ---------------------------------------------------------------------
    def start_trial(
        self,
        trial: str = "1",
        start: float = 0.0,
        g0: Mapping[str, float] | None = None,
        *,
        initial: Mapping[str, Sequence[float]] | None = None,
    ) -> list[WindowResult]:
        """Begin a trial at `start`; returns the window-0 results (its pi_0 and level L_0).

        The trial starts from the prior (uniform, or centred on ``g0[robot]`` for the
        "reported" prior), or with carry-over from the previous trial's last posterior. An
        `initial` posterior per robot (11 masses, e.g. restored from the database after a
        restart) overrides both.
        """
        if initial is not None:
            rows = []
            for r in self.robots:
                p = np.asarray(initial[r], dtype=float)
                if p.shape != self.grid.shape or np.any(p < 0) or not p.sum() > 0:
                    raise ValueError(f"initial posterior of {r} must be 11 non-negative masses")
                rows.append(p / p.sum())
            with np.errstate(divide="ignore"):
                self._log_pi = np.log(np.array(rows))
        elif not (self.carry_over and self._log_pi is not None):
            if self.prior == "reported" and g0 is None:
                raise ValueError("prior 'reported' needs the reported trust g0 for each robot")
            rows = []
            for r in self.robots:
                if self.prior == "uniform":
                    g = None
                else:
                    assert g0 is not None  # refused above
                    g = float(g0[r])
                rows.append(prior_distribution(g, self.grid, self.prior_sd))
            self._log_pi = np.log(np.array(rows))
        self._tracker = StatisticsTracker(
            self.robots, human=self.human, memory=self.memory, extra=self.model.statistics
        )
        self.trial = trial
        self._n_window = 0
        self._window_start = self._last = float(start)
        self._reset_window()
        self._refresh()
        self._open = True
        return self._results(np.zeros_like(self._log_pi), np.zeros(len(self.robots), dtype=int))

    def _reset_window(self) -> None:
        n = len(self.robots)
        self._count = [0] * n
        self._eta_sum = [0.0] * n
        self._cum = [0.0] * n
        if self._typed:  # per dyad (robot-major, inquire then instruct)
            self._count_k = [0] * (2 * n)
            self._cum_k = [0.0] * (2 * n)

    def _refresh(self) -> None:
        assert self._tracker is not None
        eta = self._tracker.linear_predictors(self._theta_endo_list)
        self._eta = eta
        exp = math.exp
        try:
            if self._typed:
                self._haz = [exp(x) for x in eta]
            else:
                self._haz = [exp(eta[2 * r]) + exp(eta[2 * r + 1]) for r in range(len(self.robots))]
        except OverflowError:
            raise NumericalError(
                "the hazard overflows (exp of the linear predictor): theta is too large for these data"
            ) from None

    def _advance(self, t: float) -> None:
        dt = t - self._last
        if dt > 0:
            cum, haz = (self._cum_k, self._haz) if self._typed else (self._cum, self._haz)
            for r in range(len(cum)):
                cum[r] += dt * haz[r]
            self._last = t

    def add(self, event: RelationalEvent) -> None:
        """Take one relational event (any type) of the current trial, in log order.

        Its time must be after the last closed window boundary (an event at ``t_k`` must be
        added before ``end_window(t_k)``) and not before the previous event.
        """
        if not self._open or self._tracker is None:
            raise RuntimeError("add() outside a trial: call start_trial() first")
        if event.time < self._last or (event.time == self._window_start and self._n_window > 0):
            raise ValueError(
                f"event at {event.time} comes after the filter has passed {self._last} "
                "(events must be added in time order, before the window they fall in is closed)"
            )
        self._advance(event.time)
        d = modelled_dyad(event, self._tracker)
        if d >= 0:
            r = d // 2
            self._count[r] += 1
            self._eta_sum[r] += self._eta[d]
            if self._typed:
                self._count_k[d] += 1
        self._tracker.add(event)
        self._refresh()

    def end_window(self, time: float) -> list[WindowResult]:
        """Close the current window at `time` (``t_k``), update and return one result per robot."""
        if not self._open or self._log_pi is None:
            raise RuntimeError("end_window() outside a trial: call start_trial() first")
        check_window_end(time, self._window_start, self._last)
        self._advance(time)
        if self._typed:
            ck, lk = self._count_k, self._cum_k
            acc = np.array([self._eta_sum, ck[0::2], ck[1::2], lk[0::2], lk[1::2]]).T
        else:
            # log f = eta_sum + count * theta_t g - cum * exp(theta_t g): one (n, 3) @ (3, 11)
            acc = np.array([self._eta_sum, self._count, self._cum]).T
        log_f = acc @ self._basis
        log_prior = self._log_pi
        if self.drift_model == "mixture":
            with np.errstate(divide="ignore"):
                log_prior = np.log(np.exp(log_prior) @ self._kernel.T)
        if self.drift > 0:
            log_prior = np.logaddexp(self._log_keep + log_prior, self._log_mix)
        log_post = log_prior + log_f
        with np.errstate(invalid="ignore"):
            log_post -= log_post.max(axis=1, keepdims=True)
        post = np.exp(log_post)
        total = post.sum(axis=1, keepdims=True)
        post /= total
        log_post -= np.log(total)
        if math.isnan(float(post.sum())):
            raise NumericalError(
                "the posterior is not finite: the integrated hazard overflows (theta too large?)"
            )
        self._log_pi = log_post
        self._n_window += 1
        out = self._results(log_f, self._count, start=self._window_start, end=time, post=post)
        self._window_start = time
        self._reset_window()
        return out

    def end_trial(self, time: float) -> list[WindowResult]:
        """Close the last window at the trial end `time` (if it has any length) and the trial."""
        out = self.end_window(time) if time > self._window_start else []
        self._open = False
        return out

    def observe_probe(self, reported: Mapping[str, float]) -> dict[str, np.ndarray]:
        """Take the trust probe answered after the trial as an observation of each robot's trust.

        ``reported[robot]`` (0-10 answer / 10) is read as ``y = g + noise``, noise normal with
        sd `probe_sd`: ``pi(g) ∝ pi(g) · exp(−(y − g)² / (2 probe_sd²))``. Call it between
        ``end_trial`` and the next ``start_trial``; with carry-over the next trial starts from
        the re-anchored posterior. Robots not in `reported` are left as they are. Returns the
        new posteriors.
        """
        if self._open or self._log_pi is None:
            raise RuntimeError("observe_probe() between trials: after end_trial()")
        for r, robot in enumerate(self.robots):
            if robot not in reported:
                continue
            y = float(reported[robot])
            if not 0.0 <= y <= 1.0:
                raise ValueError(f"probe answer for {robot} must be in [0, 1], got {y}")
            row = self._log_pi[r] - (y - self.grid) ** 2 / (2.0 * self.probe_sd**2)
            with np.errstate(invalid="ignore"):
                row = row - row.max()
            self._log_pi[r] = row - math.log(float(np.exp(row).sum()))
        return {robot: self.posterior(robot) for robot in self.robots}

    # -- views ------------------------------------------------------------------------------
    def _results(
        self,
        log_f: np.ndarray,
        counts: Sequence[int] | np.ndarray,
        start: float | None = None,
        end: float | None = None,
        post: np.ndarray | None = None,
    ) -> list[WindowResult]:
        assert self._log_pi is not None
        if post is None:
            post = np.exp(self._log_pi)
            post /= post.sum(axis=1, keepdims=True)
        t0 = self._window_start if start is None else start
        t1 = self._window_start if end is None else end
        means = (post @ self.grid).tolist()
        out = []
        for r, robot in enumerate(self.robots):
            level = means[r] if self.risk.kind == "mean" else trust_level(post[r], self.risk)
            out.append(
                WindowResult(
                    trial=self.trial or "",
                    window=self._n_window,
                    start=t0,
                    end=t1,
                    robot=robot,
                    posterior=post[r],
                    trust_level=level,
                    trust_mean=means[r],
                    n_events=int(counts[r]),
                    log_likelihood=log_f[r],
                )
            )
        return out

    def posterior(self, robot: str) -> np.ndarray:
        """The current posterior of `robot` over the grid."""
        if self._log_pi is None:
            raise RuntimeError("no posterior yet: call start_trial() first")
        p = np.exp(self._log_pi[self.robots.index(robot)])
        return p / p.sum()

    def level(self, robot: str) -> float:
        """The current trust level of `robot` under the filter's risk measure."""
        return trust_level(self.posterior(robot), self.risk)

    @property
    def window(self) -> int:
        """Index of the last closed window of the current trial (0 before the first)."""
        return self._n_window


__all__ = ["DRIFT_MODELS", "DRIFT_SD", "TrustFilter", "WindowResult"]
