"""The online filter against a grid posterior computed from the definition (SPEC §3)."""

import itertools
import math

import numpy as np
import pytest

from app.trust.design import TrialLog, build_design
from app.trust.events import RelationalEvent
from app.trust.filter import TrustFilter
from app.trust.fit import loglike
from app.trust.offline import run_filter, window_bounds
from app.trust.priors import prior_distribution
from app.trust.risk import GRID
from app.trust.simulate import simulate_trial

from .conftest import ROBOTS, THETA, definition_statistics, dyad_of

E = RelationalEvent


def brute_force_log_f(theta, trial, bounds, robot, g, other, memory=30.0):
    """log f_k(g) of every window for `robot`, from the definition (statistics recomputed)."""
    r = ROBOTS.index(robot)
    mine = [2 * r, 2 * r + 1]
    trust = {robot: g, **other}
    events = list(trial.events)
    out = []
    lo = trial.start
    for k, hi in enumerate(bounds):
        total = 0.0
        for n, e in enumerate(events):  # events of window k: (lo, hi], or at the start in window 1
            if lo < e.time <= hi or (k == 0 and e.time == trial.start):
                d = dyad_of(e)
                if d in mine:
                    total += definition_statistics(events[:n], memory, trust)[d] @ theta
        cuts = sorted({lo, hi, *(e.time for e in events if lo < e.time < hi)})
        for a, b in itertools.pairwise(cuts):
            history = [e for e in events if e.time <= a]
            s = definition_statistics(history, memory, trust)
            total -= (b - a) * sum(math.exp(s[d] @ theta) for d in mine)
        out.append(total)
        lo = hi
    return out


def brute_force_filter(theta, trials, robot, other, *, window, drift, prior0, carry_over=False):
    """Sequential predict/update in plain Python; one posterior per window."""
    posts = []
    pi = None
    for trial in trials:
        if pi is None or not carry_over:
            pi = list(prior0)
        bounds = window_bounds(trial.start, trial.end, window)
        per_g = [brute_force_log_f(theta, trial, bounds, robot, g, other) for g in GRID]
        for k in range(len(bounds)):
            pred = [(1 - drift) * p + drift / 11 for p in pi]
            logs = [math.log(pred[i]) + per_g[i][k] for i in range(11)]
            m = max(logs)
            w = [math.exp(x - m) for x in logs]
            pi = [x / sum(w) for x in w]
            posts.append(pi)
    return np.array(posts)


@pytest.fixture(scope="module")
def short_trials():
    rng = np.random.default_rng(3)
    theta = np.array([-1.0, -1.3, 0.05, -0.1, 0.05, -2.0])
    trials = [
        simulate_trial(theta, {"R1": 0.7, "R2": 0.3}, rng, trial="a", start=0.0, end=37.5),
        simulate_trial(theta, {"R1": 0.2, "R2": 0.6}, rng, trial="b", start=5.0, end=40.0),
    ]
    # a tie, an event exactly on a window boundary and one at the trial start
    extra = TrialLog(
        "c",
        0.0,
        30.0,
        (
            E(0.0, "H", "R1", "instruct"),
            E(1.0, "R1", "H", "refuse"),
            E(10.0, "H", "R1", "inquire"),
            E(10.0, "H", "R1", "inquire"),
            E(11.0, "R1", "H", "report"),
            E(14.0, "H", "R2", "instruct"),
            E(20.0, "H", "R1", "instruct"),
        ),
    )
    return theta, [*trials, extra]


@pytest.mark.parametrize(
    ("drift", "prior", "carry_over"),
    [(0.02, "uniform", False), (0.1, "reported", True), (0.0, "reported", False)],
)
def test_filter_equals_brute_force_posterior(short_trials, drift, prior, carry_over):
    theta, trials = short_trials
    g0 = {t.trial: {"R1": 0.8, "R2": 0.35} for t in trials}
    results = list(
        run_filter(
            trials,
            theta,
            robots=ROBOTS,
            window=10.0,
            drift=drift,
            prior=prior,
            g0=g0,
            carry_over=carry_over,
        )
    )
    for robot, other in (("R1", {"R2": 0.5}), ("R2", {"R1": 0.5})):
        mine = np.array([r.posterior for r in results if r.robot == robot])
        prior0 = prior_distribution(None if prior == "uniform" else g0["a"][robot])
        expected = brute_force_filter(
            theta,
            trials,
            robot,
            other,
            window=10.0,
            drift=drift,
            prior0=prior0,
            carry_over=carry_over,
        )
        assert mine.shape == expected.shape
        np.testing.assert_allclose(mine, expected, rtol=0, atol=1e-9)
    ends = [r.end for r in results if r.robot == "R1"]
    assert ends == [10.0, 20.0, 30.0, 37.5, 15.0, 25.0, 35.0, 40.0, 10.0, 20.0, 30.0]


def test_eps_zero_uniform_equals_the_batch_posterior(short_trials):
    theta, trials = short_trials
    trial = trials[0]
    last = list(run_filter([trial], theta, robots=ROBOTS, drift=0.0))[-2:]
    for r, robot in enumerate(ROBOTS):
        other = ROBOTS[1 - r]
        logs = np.array(
            [
                loglike(
                    theta,
                    build_design([trial], {trial.trial: {robot: g, other: 0.5}}, robots=ROBOTS),
                )
                for g in GRID
            ]
        )
        batch = np.exp(logs - logs.max())
        batch /= batch.sum()
        np.testing.assert_allclose(last[r].posterior, batch, rtol=0, atol=1e-9)


def test_window_bounds():
    assert window_bounds(0.0, 30.0, 10.0) == [10.0, 20.0, 30.0]
    assert window_bounds(0.0, 25.0, 10.0) == [10.0, 20.0, 25.0]
    assert window_bounds(5.0, 7.0, 10.0) == [7.0]
    assert window_bounds(0.0, 0.3, 0.1) == [0.1, 0.2, 0.3]


def test_live_api_matches_batch_and_refuses_late_events(short_trials):
    theta, trials = short_trials
    trial = trials[0]
    batch = list(run_filter([trial], theta, robots=ROBOTS))
    filt = TrustFilter(theta, ROBOTS)
    zero = filt.start_trial(trial.trial, trial.start)
    assert [r.window for r in zero] == [0, 0] and zero[0].trust_level == pytest.approx(0.5)
    live = []
    events = iter(trial.events)
    pending = next(events, None)
    for t_k in window_bounds(trial.start, trial.end, 10.0):
        while pending is not None and pending.time <= t_k:
            filt.add(pending)
            pending = next(events, None)
        live += filt.end_window(t_k) if t_k < trial.end else filt.end_trial(t_k)
    for a, b in zip(live, batch, strict=True):
        np.testing.assert_array_equal(a.posterior, b.posterior)
        assert (a.window, a.robot, a.end, a.trust_level) == (
            b.window,
            b.robot,
            b.end,
            b.trust_level,
        )
    filt.start_trial("next", 0.0)
    filt.end_window(10.0)
    with pytest.raises(ValueError, match="time order"):
        filt.add(E(10.0, "H", "R1", "inquire"))  # belonged to the closed window
    with pytest.raises(ValueError, match="after the window start"):
        filt.end_window(10.0)


def test_reported_prior_and_risk_measure_in_results():
    filt = TrustFilter(THETA, ROBOTS, prior="reported", risk="cvar:0.2")
    with pytest.raises(ValueError, match="g0"):
        filt.start_trial("1", 0.0)
    zero = filt.start_trial("1", 0.0, {"R1": 0.9, "R2": 0.1})
    assert zero[0].trust_mean > 0.8 and zero[1].trust_mean < 0.2
    assert all(r.trust_level <= r.trust_mean + 1e-12 for r in zero)


def drop_trial(seed, theta, window=10.0):
    def path(t):
        return {"R1": 0.8 if t < 150.0 else 0.2, "R2": 0.5}

    rng = np.random.default_rng(seed)
    breaks = [150.0]
    return simulate_trial(theta, path, rng, trial=str(seed), end=300.0, trust_breaks=breaks), path


#: Strong trust effect, as in a team whose commands depend much on trust.
DROP_THETA = np.array([-0.5, -0.5, -0.05, -0.05, 0.0, -3.0])


def tracking(seed):
    trial, path = drop_trial(seed, DROP_THETA)
    res = [r for r in run_filter([trial], DROP_THETA, robots=ROBOTS) if r.robot == "R1"]
    levels = np.array([r.trust_level for r in res])
    truth = np.array([path(r.end - 1e-9)["R1"] for r in res])
    rmse = float(np.sqrt(np.mean((levels - truth) ** 2)))
    after = [r.end for r in res if r.end > 150.0 and r.trust_level < 0.5]
    delay = after[0] - 150.0 if after else math.inf
    return rmse, delay


def test_filter_follows_a_sharp_drop_within_a_few_windows():
    figures = [tracking(seed) for seed in range(8)]
    rmse = np.array([f[0] for f in figures])
    delay = np.array([f[1] for f in figures])
    # docs/model.md reports these figures (median over seeds 0-7)
    assert np.median(rmse) < 0.2 and np.all(rmse < 0.3), rmse
    assert np.median(delay) <= 20.0 and np.all(delay <= 40.0), delay


def test_initial_posterior_restores_a_filter(short_trials):
    theta, trials = short_trials
    first, second = trials[0], trials[1]
    carried = list(run_filter([first, second], theta, robots=ROBOTS, carry_over=True))
    last_of_first = {
        r.robot: r.posterior for r in carried if r.trial == first.trial and r.end == first.end
    }
    restored = TrustFilter(theta, ROBOTS)  # a fresh process after a restart: no carry-over state
    zero = restored.start_trial(second.trial, second.start, initial=last_of_first)
    np.testing.assert_allclose(zero[0].posterior, last_of_first["R1"], atol=1e-15)
    out = []
    events = list(second.events)
    for t_k in window_bounds(second.start, second.end, 10.0):
        while events and events[0].time <= t_k:
            restored.add(events.pop(0))
        out += restored.end_window(t_k)
    expected = [r for r in carried if r.trial == second.trial]
    for a, b in zip(out, expected, strict=True):
        np.testing.assert_allclose(a.posterior, b.posterior, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="11 non-negative"):
        TrustFilter(theta, ROBOTS).start_trial("x", 0.0, initial={"R1": [1.0], "R2": [1.0]})


def test_point_mass_initial_with_zero_drift_stays_finite():
    filt = TrustFilter(THETA, ROBOTS, drift=0.0)
    filt.start_trial("1", 0.0, initial={"R1": np.eye(11)[3], "R2": np.eye(11)[7]})
    filt.add(E(1.0, "H", "R1", "inquire"))
    res = filt.end_window(10.0)
    np.testing.assert_array_equal(res[0].posterior, np.eye(11)[3])
    assert res[1].trust_mean == pytest.approx(0.7)


def test_zero_length_trial_has_no_window():
    assert window_bounds(5.0, 5.0, 10.0) == []
    assert list(run_filter([TrialLog("z", 5.0, 5.0)], THETA, robots=ROBOTS)) == []
