"""The trust-dynamics filter averaged over parameter points (app.trust.dynamics.DynamicsMixture)
and the fit's Laplace approximation (app.trust.dynamics_fit.fit_laplace) against independent
computations: the definition-level brute force of tests/trust/test_dynamics.py at each point,
mixed by Bayes' rule, and the brute force's log posterior differentiated by scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import approx_fprime

from app.trust.dynamics import DynamicsMixture, continuous_quantile
from app.trust.dynamics_fit import (
    PersonData,
    fit_dynamics,
    fit_laplace,
    free_parameters,
    kinds_seen,
    params_from,
    run_trial,
)
from tests.trust.conftest import ROBOTS
from tests.trust.test_dynamics import EXTENDED, PARAMS, TEMPERED, brute_force, two_trials

__all__ = ["two_trials"]  # the fixture, shared

#: three parameter points that differ in the trust coefficient, the gains, the relaxation and
#: the report noise, with unequal prior weights
POINTS = [
    PARAMS,
    EXTENDED.replace(relax_time=15.0, report_sd=0.2, gains={"success": 0.3, "refuse": -0.4}),
    TEMPERED.replace(theta={**PARAMS.theta, "trust": -0.8}, baseline_mean=0.35, diffusion=0.05),
]
WEIGHTS = [0.2, 0.5, 0.3]


def _run_mixture(points, weights, trials, g0=None, reports=None):
    filt = DynamicsMixture(points, ROBOTS, weights=weights)
    got = []
    for k, trial in enumerate(trials):
        filt.start_trial(trial.trial, trial.start, g0 if k == 0 else None)
        run_trial(filt, trial, 10.0, lambda t, res: got.append(res))
        if reports and reports[k]:
            filt.observe_report(reports[k])
    return filt, got


def test_mixture_equals_bayes_rule_over_the_points_brute_force(two_trials):
    g0 = {"R1": 0.7, "R2": 0.3}
    reports = [{"R1": 0.8, "R2": 0.2}, None]
    each = []
    for p in POINTS:
        trace: list[float] = []
        log_z, marginals = brute_force(p, two_trials, g0, reports, trace=trace)
        each.append((log_z, marginals, trace))
    filt, got = _run_mixture(POINTS, WEIGHTS, two_trials, g0, reports)
    log_prior = np.log(WEIGHTS)
    final = log_prior + np.array([z for z, _, _ in each])
    assert filt.log_evidence == pytest.approx(
        float(np.log(np.exp(final - final.max()).sum()) + final.max()), abs=1e-9
    )
    assert len(got) == 6
    moved = 0.0
    for n, results in enumerate(got):
        lp = log_prior + np.array([tr[n] for _, _, tr in each])  # evidence up to window n
        w = np.exp(lp - lp.max())
        w /= w.sum()
        for r in (0, 1):
            want = sum(wk * m[n][r] for wk, (_, m, _) in zip(w, each, strict=True))
            np.testing.assert_allclose(results[r].posterior, want, atol=1e-10)
            assert results[r].trust_level == pytest.approx(float(want @ np.linspace(0, 1, 21)))
            lo, hi = results[r].band
            assert lo == pytest.approx(continuous_quantile(want, 0.1), abs=1e-9)
            assert hi == pytest.approx(continuous_quantile(want, 0.9), abs=1e-9)
        moved = max(moved, float(np.abs(w - WEIGHTS).max()))
    assert moved > 0.05  # the data moved the points' weights: the test tells weights apart


def test_one_point_is_the_filter(two_trials):
    from tests.trust.test_dynamics import _run

    plain, want = _run(EXTENDED, two_trials, {"R1": 0.6, "R2": 0.4})
    mix, got = _run_mixture([EXTENDED], None, two_trials, {"R1": 0.6, "R2": 0.4})
    assert mix.log_evidence == pytest.approx(plain.log_evidence, abs=1e-12)
    for res, (g1, g2) in zip(got, want, strict=True):
        np.testing.assert_allclose(res[0].posterior, g1, atol=1e-14)
        np.testing.assert_allclose(res[1].posterior, g2, atol=1e-14)


def test_mixture_refuses_bad_weights():
    with pytest.raises(ValueError, match="at least one"):
        DynamicsMixture([], ROBOTS)
    with pytest.raises(ValueError, match="weights"):
        DynamicsMixture([PARAMS, EXTENDED], ROBOTS, weights=[1.0])
    with pytest.raises(ValueError, match="weights"):
        DynamicsMixture([PARAMS, EXTENDED], ROBOTS, weights=[0.0, 0.0])


def test_laplace_is_the_brute_force_posteriors_curvature(two_trials):
    people = [
        PersonData("x", two_trials[:1], [{"R1": 0.8, "R2": 0.3}]),
        PersonData("y", two_trials[1:], [{"R1": 0.6, "R2": 0.5}]),
    ]
    names = ["trust", "gain_failure", "report_sd"]
    fit = fit_dynamics(people, population=PARAMS, free_names=names, standard_errors=False)
    lap = fit_laplace(people, fit, ROBOTS, population=PARAMS)
    assert [f.name for f in lap.free] == names
    free = [f for f in free_parameters(PARAMS, kinds_seen(people)) if f.name in names]

    def objective(z):
        values = {f.name: f.from_z(zi) for f, zi in zip(free, z, strict=True)}
        prior = sum(
            0.5 * ((zi - f.to_z(f.centre)) / f.prior_sd) ** 2 for f, zi in zip(free, z, strict=True)
        )
        params = params_from(PARAMS, free, values)
        return -sum(brute_force(params, p.trials, None, p.reports)[0] for p in people) + prior

    z = np.array([f.to_z(fit.estimate[f.name]) for f in free])
    np.testing.assert_allclose(lap.z, z, atol=1e-12)
    assert lap.log_posterior == pytest.approx(fit.log_posterior, abs=1e-8)
    assert lap.log_posterior == pytest.approx(-objective(z), abs=1e-8)
    assert lap.params(lap.z) == fit.params
    # the Hessian by differences of scipy's gradient of the brute force (another step)
    step = 2e-3
    hess = np.array(
        [
            (
                approx_fprime(z + step * e, objective, 1e-5)
                - approx_fprime(z - step * e, objective, 1e-5)
            )
            / (2 * step)
            for e in np.eye(len(z))
        ]
    )
    hess = (hess + hess.T) / 2
    np.testing.assert_allclose(np.linalg.inv(lap.cov), hess, rtol=2e-3, atol=2e-3)
    # nowhere wider than the prior
    prior_cov = np.diag([f.prior_sd**2 for f in free])
    assert np.linalg.eigvalsh(prior_cov - lap.cov).min() > -1e-12


def test_draws_are_antithetic_pairs_of_the_laplace_law(two_trials):
    people = [PersonData("x", two_trials[:1], [{"R1": 0.8, "R2": 0.3}])]
    fit = fit_dynamics(
        people, population=PARAMS, free_names=["trust", "relax_time"], standard_errors=False
    )
    lap = fit_laplace(people, fit, ROBOTS, population=PARAMS)
    assert lap.draws(1) == [fit.params]
    odd = lap.draws(5, seed=3)
    assert odd[0] == fit.params and odd[1:] == lap.draws(4, seed=3)
    pts = lap.draws(4000, seed=1)
    zs = np.array([[f.to_z(p.flat()[f.name]) for f in lap.free] for p in pts])  # type: ignore[arg-type]
    np.testing.assert_allclose((zs[0::2] + zs[1::2]) / 2, np.broadcast_to(lap.z, (2000, 2)))
    np.testing.assert_allclose(zs.mean(axis=0), lap.z, atol=1e-12)
    sd = np.sqrt(np.diag(lap.cov))
    np.testing.assert_allclose(np.cov(zs.T), lap.cov, atol=0.1 * float(sd.max()) ** 2)
    assert math.isfinite(float(sd.sum()))


def test_the_validity_cells_mixture_is_the_mixture_filter_on_the_participant():
    """``DynamicsConfig.run`` with a tuple of points runs DynamicsMixture (with one point it is
    the plain filter), on a participant of the renewal generator."""
    from app.trust.dynamics import DynamicsFilter
    from app.trust.dynamics_fit import trial_gaps
    from app.validity.estimates import HALF_STEP
    from app.validity.generators import participant
    from app.validity.validation import DynamicsConfig

    person = participant("renewal", "p", np.random.default_rng(5), n_trials=2, drop=True)
    cfg = DynamicsConfig()
    points = (PARAMS, POINTS[1])

    def direct(filt):
        out = []
        gaps = trial_gaps([t.log for t in person.trials], person.reported_at)
        for k, trial in enumerate(person.trials):
            log = trial.log
            filt.start_trial(log.trial, log.start, person.reported if k == 0 else None, gaps[k])
            run_trial(
                filt,
                log,
                10.0,
                lambda t, res: out.extend(
                    (r.trust_level, r.band[0] + HALF_STEP, r.band[1] - HALF_STEP) for r in res
                ),
            )
        return np.array(out)

    def table(est):
        return np.array(list(zip(est.level, est.lo, est.hi, strict=True)))

    want = direct(DynamicsMixture(points, ROBOTS))
    np.testing.assert_allclose(table(cfg.run(points, person)), want, atol=1e-12)
    plain = table(cfg.run(PARAMS, person))
    np.testing.assert_allclose(table(cfg.run((PARAMS,), person)), plain, atol=1e-12)
    np.testing.assert_allclose(direct(DynamicsFilter(PARAMS, ROBOTS)), plain, atol=1e-12)
    assert np.abs(plain - want).max() > 1e-3


def test_validate_refuses_parameter_points_for_the_papers_model():
    from app.validity.cli import _config, build_parser

    args = build_parser().parse_args(["--parameter-points", "4"])
    with pytest.raises(ValueError, match="parameter-points"):
        _config(args)
    args = build_parser().parse_args(["--model", "trust-dynamics", "--parameter-points", "0"])
    with pytest.raises(ValueError, match="at least 1"):
        _config(args)
    args = build_parser().parse_args(["--model", "recommended", "--parameter-points", "5"])
    assert _config(args).dynamics.parameter_points == 5  # type: ignore[union-attr]


def test_laplace_holds_a_wrong_way_direction_at_the_map():
    """Where the likelihood's curvature (Hessian less the prior's precision) is negative the
    law has no spread; elsewhere it is the inverse Hessian."""
    from app.trust.dynamics_fit import laplace_covariance

    rng = np.random.default_rng(2)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    prior = np.array([1.0, 1.0, 1.0])  # precision 1: unit prior sd
    lik = (q * np.array([5.0, 2.0, -0.5])) @ q.T  # one direction curves the wrong way
    cov = laplace_covariance(lik + np.diag(prior), prior)
    assert float(q[:, 2] @ cov @ q[:, 2]) < 1e-6  # held at the MAP
    for k, c in ((0, 5.0), (1, 2.0)):
        assert float(q[:, k] @ cov @ q[:, k]) == pytest.approx(1.0 / (c + 1.0), rel=1e-6)
    # a concave likelihood: the plain inverse Hessian
    good = (q * np.array([5.0, 2.0, 0.5])) @ q.T + np.diag(prior)
    np.testing.assert_allclose(laplace_covariance(good, prior), np.linalg.inv(good), atol=1e-12)
    assert np.linalg.eigvalsh(np.diag(1 / prior) - cov).min() > -1e-12
