"""The ``participants`` generator's limit (app.validity.limits_participants) against the
generator itself: its replay is the participant's own trust, its likelihood the sampler's own
probability computed independently from the log, and on the generator's data it beats the
simple methods with a calibrated band."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.stats import norm

from app.constants import SEED_MAX
from app.trust.events import HUMAN, INQUIRE, INSTRUCT
from app.trust.statistics import StatisticsTracker
from app.validity.baselines import constant_baseline, fixed_baseline
from app.validity.estimates import trial_windows
from app.validity.limits_participants import (
    ParticipantsOracle,
    Pool,
    practice_pool,
    rating_loglik,
)
from app.validity.metrics import score
from app.validity.participants import (
    PRACTICE_AUTONOMY,
    Person,
    _play,
    _settings,
    participants_participant,
)

ROBOTS = ("R1", "R2")
TEMPO = 1.3


def _with_person(seed: int, n_trials: int = 2):
    """A participant of the generator, and its own pool: its traits and trust after practice
    (replayed from the generator's seeds, as the generator draws them)."""
    p = participants_participant(
        "p", np.random.default_rng(seed), tempo=TEMPO, n_trials=n_trials, drop=True
    )
    rng = np.random.default_rng(seed)
    person = Person(int(rng.integers(SEED_MAX + 1)), _settings(TEMPO))
    game = int(rng.integers(SEED_MAX + 1))
    _play(person, "x", game, PRACTICE_AUTONOMY, condition=None, started_at=0.0)
    tr = person.traits
    pool = Pool(
        np.array([[person.trust.level[r] for r in ROBOTS]]),
        np.array([tr.set_point]),
        np.array([tr.sensitivity]),
        np.array([tr.rate_offset]),
        np.zeros(1),
    )
    return p, person, pool


@pytest.mark.parametrize("seed", [0, 3])
def test_replay_is_the_participants_own_trust(seed):
    """Given the person's own traits and trust after practice, the oracle's trust at every
    window end is the generator's latent trust there, exactly (the stream is complete)."""
    p, _, pool = _with_person(seed)
    assert p.drop_trial is not None
    trials = {t.log.trial: t for t in p.trials}
    n = 0
    for (trial, t_k), snap, _ in ParticipantsOracle(TEMPO, pool=pool).filter(p):
        truth = trials[trial].truth.at(t_k)
        # to rounding: numpy's exp may differ from math.exp in the last bit
        assert [float(snap[j][0]) for j in range(2)] == pytest.approx(
            [truth[r] for r in ROBOTS], abs=1e-12
        )
        n += 1
    assert n == sum(len(list(trial_windows(t.log, 10.0))) for t in p.trials)


def _independent_loglik(p, person, after_practice) -> float:
    """log P(report after practice, every tick's command draw) from the log and the latent
    path, the way app.game.human_commands.CommandSampler draws (not from the stream)."""
    s = _settings(TEMPO)
    noise, bias_sd = s.surveys.noise, s.surveys.bias_sd

    def report(b: float) -> float:
        out = norm.pdf(b, 0.0, bias_sd)
        for r in ROBOTS:
            y = round(p.reported[r] * 10)
            c = 10 * after_practice[r] + b
            hi = 1.0 if y >= 10 else norm.cdf((y + 0.5 - c) / noise)
            lo = 0.0 if y <= 0 else norm.cdf((y - 0.5 - c) / noise)
            out *= hi - lo
        return out

    total = math.log(quad(report, -8 * bias_sd, 8 * bias_sd, epsabs=1e-14, limit=200)[0])
    theta = np.array([s.commands.theta[n] for n in s.commands.theta])
    scale = math.exp(person.traits.rate_offset)
    for trial in p.trials:
        log = trial.log
        tracker = StatisticsTracker(ROBOTS, memory=30.0)
        events, i = log.events, 0
        sent = [e for e in log.events if e.sender == HUMAN and e.type in (INQUIRE, INSTRUCT)]
        times = trial.truth.times
        last = -math.inf
        for t in times:
            dt = 0.1
            while i < len(events) and events[i].time <= t + 1e-9:
                tracker.add(events[i])
                i += 1
            now = [e for e in sent if abs(e.time - (t + dt)) < 1e-6]
            if t + dt < last + 2.0 - 1e-9:  # the 2 s gap: no draw
                assert not now
                continue
            rates = tracker.rates(theta, trial.truth.at(t)) * scale
            lam = float(rates.sum())
            if now:
                (e,) = now
                d = tracker.dyads.index((HUMAN, e.receiver, e.type))
                total += math.log(-math.expm1(-dt * lam)) + math.log(rates[d] / lam)
                last = t + dt
            else:
                total -= dt * lam
    return total


@pytest.mark.parametrize("seed", [1, 4])
def test_likelihood_is_the_samplers_probability(seed):
    p, person, pool = _with_person(seed)
    after = {r: float(pool.trust[0, j]) for j, r in enumerate(ROBOTS)}
    *_, (_, _, logw) = ParticipantsOracle(TEMPO, pool=pool, nodes=60).filter(p)
    assert float(logw[0]) == pytest.approx(_independent_loglik(p, person, after), abs=1e-7)


@settings(max_examples=50, deadline=None)
@given(
    g=st.floats(0.02, 0.98),
    b=st.floats(-3.0, 3.0),
    noise=st.floats(0.3, 2.0),
)
def test_rating_probabilities_sum_to_one_and_match_the_rounding(g, b, noise):
    ps = [
        float(np.exp(rating_loglik(y / 10, np.array([g]), np.array([b]), noise))[0])
        for y in range(11)
    ]
    assert sum(ps) == pytest.approx(1.0, abs=1e-12)
    y = 4
    want = norm.cdf(y + 0.5, 10 * g + b, noise) - norm.cdf(y - 0.5, 10 * g + b, noise)
    assert ps[y] == pytest.approx(want, abs=1e-12)


def test_pool_replicas_are_weighted_to_the_population():
    """The replicas' importance weights have mean 1 and give the population's traits (the
    weight is a likelihood ratio under the practice actually played)."""
    pool = practice_pool(1.0, 20, seed=0, replicas=50)
    w = np.exp(pool.log_weight)
    assert np.all(pool.log_weight[::50] == 0.0)  # each game's own person
    # heavy-tailed (a likelihood ratio), so loose: the ratio inverted has a mean in the 1000s
    assert 0.5 < w.mean() < 2.0
    assert np.average(pool.set_point, weights=w) == pytest.approx(0.6, abs=0.05)


@pytest.mark.slow
def test_limit_beats_simple_methods_with_a_calibrated_band():
    rng = np.random.default_rng(11)
    people = [
        participants_participant(f"p{i}", rng, tempo=TEMPO, n_trials=2, drop=bool(i % 2))
        for i in range(8)
    ]
    oracle = ParticipantsOracle(TEMPO, n=60, replicas=16, seed=1)
    limit = score("participants", 0, "limit", people, [oracle.run(p) for p in people])
    const = score("participants", 0, "c", people, [constant_baseline(p, 10.0) for p in people])
    half = score("participants", 0, "h", people, [fixed_baseline(p, 0.5, 10.0) for p in people])
    assert limit.rmse < min(const.rmse, half.rmse) - 0.03
    assert 0.65 <= limit.cover80 <= 0.95
