"""The limit of the ``participants`` generator: the posterior of the synthetic participant's latent
trust under its own process (the table's ``limit (exact posterior)`` row), by importance
sampling over people drawn from that process.

The ``participants`` generator (app.validity.participants) draws a person's traits (initial
trust per robot, set point, sensitivity, rate offset, rating bias, reaction; app.participants.
traits), plays one practice trial whose log no method is given, reports trust after it, then
plays the main trials. Given the person's traits and its trust at the end of practice, its trust
in the main trials is a **deterministic function of what it saw**: every event it applied (a
reply, a success on the map, the drop's failures, the lost game's failure, an obeyed
instruction gone wrong; each a step of known size times its sensitivity), every tick's
relaxation toward its set point and the drain of the robots that looked pointless to it. Its
commands are drawn per tick from the BREM hazard ``exp(theta·S_d + offset)`` with the latent
trust as ``G``; the statistics ``S_d`` come from the log, the caps (2 s gap) from the command
times. The generator keeps that record per trial (``SyntheticTrial.stream``,
app.validity.participants.Stream); the oracle replays it for every particle.

What the posterior integrates over, with the process's own distributions:

- **the practice**: its trust at the end of practice, jointly with the traits that trust
  depends on, is drawn by *playing practice trials of fresh people* from the generator itself
  (the pool: ``n`` people, each its own traits and game; the pool is the prior sample, shared by
  every participant of a cell). This is exact in the limit of the pool's size: the practice's
  events, commands and game are integrated over by simulation, not approximated;
- **the rating bias** (``N(0, 0.8)`` points, shared by all of a person's answers): by
  Gauss-Hermite quadrature (``nodes`` points); a rating is
  ``clip(round(10 g + bias + N(0, 0.8²)), 0, 10)``;
- **the commands**: per tick, no command with probability ``exp(−dt Σ_d λ_d)``, a command of
  dyad ``d`` with ``(1 − exp(−dt Σ λ)) λ_d / Σ λ``; a capped tick draws nothing and says
  nothing. The robots' replies, the game and the person's own actions do not depend on its
  trust given the commands, so they cancel.

The estimate at each window end ``t_k`` is the posterior mean of the trust at ``t_k`` (the
latent trust the table scores, the value at the last tick at or before ``t_k``) given the report
after practice and every tick whose draw is over by ``t_k``; the band its weighted 0.1 and 0.9
quantiles. With ``probes=True`` each trial's probe is read once the trial is over.

Not integrated over, so the row is the limit up to these: the stream records at each tick which
robots looked pointless, where the log's exposures (app.autonomy.seen.IdleWatch) hold the same
seconds in 1 s chunks (the views the platform replays hold them per tick); and the person's own
actions carry a little information on its reaction trait, which the practice's trust depends on
(the timing of its actions is not modelled here).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.special import log_ndtr, logsumexp, ndtr

from app.constants import ROBOTS, SEED_MAX
from app.participants import SyntheticParticipant as Person
from app.participants.settings import ParticipantSettings, TrustSettings
from app.validity.estimates import Estimates, trial_windows, window_estimates
from app.validity.participants import (
    DRAW,
    EVENT,
    PRACTICE_AUTONOMY,
    RELAX,
    RecordingTrust,
    Stream,
    _play,
    _settings,
)
from app.validity.synthetic import SyntheticParticipant

#: the pool's size (people whose practice is played) and the particles per practice played:
#: see docs/validity.md for their Monte Carlo error
POOL, REPLICAS = 1000, 16


@dataclass(frozen=True)
class Pool:
    """Particles after practice: trust per robot (n, 2), set point, sensitivity, rate offset, and
    each one's log importance weight (its practice's command likelihood ratio)."""

    trust: np.ndarray
    set_point: np.ndarray
    sensitivity: np.ndarray
    offset: np.ndarray
    log_weight: np.ndarray

    def __len__(self) -> int:
        return len(self.set_point)


def draw_traits(settings: ParticipantSettings, n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` people's (initial R1, initial R2, set point, sensitivity, rate offset) from the
    population (app.participants.traits.draw_traits' distributions)."""
    t = settings.trust
    lo, hi = t.floor, 1.0 - t.floor
    out = np.empty((n, 5))
    out[:, 0:2] = np.clip(rng.normal(t.initial_mean, t.initial_sd, (n, 2)), lo, hi)
    out[:, 2] = np.clip(rng.normal(t.set_point_mean, t.set_point_sd, n), lo, hi)
    out[:, 3] = np.exp(rng.normal(0.0, t.sensitivity_sd, n))
    out[:, 4] = rng.normal(0.0, settings.commands.rate_sd, n)
    return out


def practice_pool(tempo: float, n: int, seed: int = 0, replicas: int = 1) -> Pool:
    """`n` fresh people of the generator, each after its practice trial (its own game), and
    ``replicas − 1`` more particles per game: the same practice (its events, views and
    commands) under traits drawn afresh from the population, weighted by the ratio of that
    practice's command likelihood under them to the likelihood under the person's own (an
    importance weight of an augmented space: the game and the person's actions given its
    commands do not depend on the traits drawn, so they cancel)."""
    rng = np.random.default_rng([seed, 7031, round(tempo * 1e6)])
    settings = _settings(tempo)
    theta_t = settings.commands.theta["trust"]
    parts: list[np.ndarray] = []
    for i in range(n):
        person = Person(int(rng.integers(SEED_MAX + 1)), settings)
        tr = person.traits
        person.trust = RecordingTrust(settings.trust, tr.initial, tr.set_point, tr.sensitivity)
        game_seed = int(rng.integers(SEED_MAX + 1))
        _, _, _, stream = _play(person, f"pool{i}", game_seed, PRACTICE_AUTONOMY, condition=None)
        assert stream is not None
        own = [tr.initial[r] for r in ROBOTS] + [tr.set_point, tr.sensitivity, tr.rate_offset]
        traits = np.vstack([np.array(own)[None, :], draw_traits(settings, replicas - 1, rng)])
        replay = TrustReplay(settings.trust, traits[:, 0:2], traits[:, 2], traits[:, 3])
        ll = np.zeros(replicas)
        for op in stream.ops:
            if op[0] == EVENT:
                replay.event(op[1], op[2])
            elif op[0] == RELAX:
                replay.relax(op[1], op[2])
            elif not op[3]:
                ll += draw_loglik(replay.g, traits[:, 4], theta_t, op)
        # the replay reproduces the person's own trust (replica 0), to rounding (np.exp)
        assert all(abs(replay.g[j][0] - person.trust.level[r]) < 1e-9 for j, r in enumerate(ROBOTS))
        parts.append(np.column_stack([*replay.g, traits[:, 2:], ll - ll[0]]))
    a = np.vstack(parts)
    return Pool(a[:, 0:2].copy(), a[:, 2].copy(), a[:, 3].copy(), a[:, 4].copy(), a[:, 5].copy())


def draw_loglik(g: list[np.ndarray], offset: np.ndarray, theta_t: float, op: tuple) -> np.ndarray:
    """log P(a tick's draw) per particle (an uncapped ``DRAW`` op): no command with
    ``exp(−dt Σ_d λ_d)``, dyad d with ``(1 − exp(−dt Σ λ)) λ_d / Σ λ``; ``λ_d = exp(η_d + θ_T
    g_r(d) + offset)``, dyads robot-major (inquire, instruct per robot)."""
    _, _, dt, _, eta, dyad = op
    e = [np.exp(theta_t * gr + offset) for gr in g]
    lam = [e[d // 2] * math.exp(eta[d]) for d in range(len(eta))]
    total = sum(lam)
    if dyad < 0:
        return -dt * total
    return np.log(-np.expm1(-dt * total)) + np.log(lam[dyad] / total)


def rating_loglik(y01: float, g: np.ndarray, bias: np.ndarray, noise: float) -> np.ndarray:
    """log P(rating = y | trust g, bias b): ``clip(round(10 g + b + N(0, noise²)), 0, 10)``."""
    y = round(y01 * 10)
    centre = 10.0 * g + bias
    if y <= 0:
        return log_ndtr((0.5 - centre) / noise)
    if y >= 10:
        return log_ndtr((centre - 9.5) / noise)
    p = ndtr((y + 0.5 - centre) / noise) - ndtr((y - 0.5 - centre) / noise)
    with np.errstate(divide="ignore"):
        return np.log(np.maximum(p, 0.0))


class TrustReplay:
    """Every particle's trust, moved by a stream's ops exactly as app.participants.trust moves
    the participant's own (vectorised over particles)."""

    def __init__(
        self,
        settings: TrustSettings,
        trust: np.ndarray,
        set_point: np.ndarray,
        sensitivity: np.ndarray,
    ) -> None:
        self.settings = settings
        self.g = [trust[:, j].copy() for j in range(trust.shape[1])]
        self.s = set_point
        self.k = sensitivity
        self._factors: dict[float, tuple[float, np.ndarray]] = {}

    def _clip(self, g: np.ndarray) -> np.ndarray:
        f = self.settings.floor
        return np.minimum(1.0 - f, np.maximum(f, g))

    def event(self, robot: int, step: float) -> None:
        d = np.minimum(1.0, self.k * abs(step))
        g = self.g[robot]
        self.g[robot] = self._clip(g + d * (1.0 - g) if step > 0 else g - d * g)

    def relax(self, dt: float, pointless: tuple[bool, ...]) -> None:
        factors = self._factors.get(dt)
        if factors is None:
            st = self.settings
            factors = self._factors[dt] = (
                math.exp(-dt / st.relax_time),
                np.exp(-self.k * st.pointless_rate * dt),
            )
        keep, drain = factors
        for j, looks in enumerate(pointless):
            g = self.s + (self.g[j] - self.s) * keep
            if looks:
                g = g * drain
            self.g[j] = self._clip(g)


class ParticipantsOracle:
    """The posterior of the ``participants`` generator's latent trust (module docstring)."""

    def __init__(
        self,
        tempo: float,
        n: int = POOL,
        seed: int = 0,
        replicas: int = REPLICAS,
        *,
        probes: bool = False,
        nodes: int = 40,
        pool: Pool | None = None,
    ) -> None:
        self.tempo = tempo
        self.n = n
        self.seed = seed
        self.replicas = replicas
        self.probes = probes
        self.nodes = nodes
        self._pool = pool
        settings = _settings(tempo)
        self.trust_settings = settings.trust
        self.theta_trust = settings.commands.theta["trust"]
        self.noise = settings.surveys.noise
        self.bias_sd = settings.surveys.bias_sd
        self.min_ess = math.inf  # the smallest effective sample size at a window end

    @property
    def pool(self) -> Pool:
        if self._pool is None:
            self._pool = practice_pool(self.tempo, self.n, self.seed, self.replicas)
        return self._pool

    def run(self, p: SyntheticParticipant, window: float = 10.0) -> Estimates:
        per_robot: dict[str, dict[tuple[str, float], tuple[float, float, float]]] = {
            r: {} for r in ROBOTS
        }
        for key, snap, logw in self.filter(p, window):
            w = np.exp(logw - logw.max())
            w /= w.sum()
            self.min_ess = min(self.min_ess, float(1.0 / (w @ w)))
            for j, r in enumerate(ROBOTS):
                per_robot[r][key] = (float(w @ snap[j]), *_quantiles(snap[j], w))
        return window_estimates(p, window, per_robot)

    def filter(
        self, p: SyntheticParticipant, window: float = 10.0
    ) -> Iterator[tuple[tuple[str, float], list[np.ndarray], np.ndarray]]:
        """Yields ``((trial, t_k), trust per robot at t_k, log weight)`` per window end."""
        pool = self.pool
        replay = TrustReplay(self.trust_settings, pool.trust, pool.set_point, pool.sensitivity)
        x, wq = np.polynomial.hermite.hermgauss(self.nodes)
        bias = math.sqrt(2.0) * self.bias_sd * x
        log_b = np.log(wq / math.sqrt(math.pi))[None, :] + np.zeros((len(pool), 1))
        for j, r in enumerate(ROBOTS):  # the report after practice
            log_b = log_b + rating_loglik(p.reported[r], replay.g[j][:, None], bias, self.noise)
        commands = pool.log_weight.copy()
        theta_t, offset = self.theta_trust, pool.offset
        for trial in p.trials:
            stream = trial.stream
            if not isinstance(stream, Stream):
                raise ValueError(f"trial {trial.log.trial} has no participant's stream")
            ends = [t_k for t_k, _ in trial_windows(trial.log, window)]
            i = 0
            snap = list(replay.g)
            for op in stream.ops:
                if op[0] == EVENT:
                    replay.event(op[1], op[2])
                elif op[0] == RELAX:
                    replay.relax(op[1], op[2])
                else:
                    assert op[0] == DRAW
                    _, t, dt, capped, _, _ = op
                    snap = list(replay.g)  # the trust of this tick (its value in the path)
                    while i < len(ends) and ends[i] < t + dt - 1e-9:  # this draw is after t_k
                        yield (trial.log.trial, ends[i]), snap, logsumexp(log_b, axis=1) + commands
                        i += 1
                    if not capped:
                        commands += draw_loglik(replay.g, offset, theta_t, op)
            for t_k in ends[i:]:  # the trial's end: every draw is over
                yield (trial.log.trial, t_k), snap, logsumexp(log_b, axis=1) + commands
            if self.probes:  # the probe after the trial, of its trust then
                for j, r in enumerate(ROBOTS):
                    log_b = log_b + rating_loglik(
                        trial.probe[r], replay.g[j][:, None], bias, self.noise
                    )


def _quantiles(values: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    order = np.argsort(values)
    cdf = np.cumsum(w[order])
    n = len(values)
    lo = float(values[order][min(int(np.searchsorted(cdf, 0.1)), n - 1)])
    hi = float(values[order][min(int(np.searchsorted(cdf, 0.9)), n - 1)])
    return lo, hi


__all__ = [
    "POOL",
    "REPLICAS",
    "ParticipantsOracle",
    "Pool",
    "TrustReplay",
    "draw_loglik",
    "draw_traits",
    "practice_pool",
    "rating_loglik",
]
