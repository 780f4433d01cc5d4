"""The Newton fit against statsmodels' Poisson GLM, finite differences and known theta (SPEC §3)."""

import warnings

import numpy as np
import pytest
import statsmodels.api as sm

from app.trust.design import TrialLog, build_design
from app.trust.errors import (
    ConvergenceError,
    ConvergenceWarning,
    EmptyRiskSetError,
    NotIdentifiableError,
    SeparationError,
)
from app.trust.events import RelationalEvent
from app.trust.fit import fit_brem, hessian, loglike, newton, score

from .conftest import THETA


@pytest.fixture(scope="module")
def design(practice):
    trials, trust = practice
    return build_design(trials, trust)


def test_fit_equals_statsmodels_poisson_glm_with_exposure(design):
    assert np.all(design.exposure[design.y > 0] > 0), "fixture must have no ties"
    result = fit_brem(design)
    X, y, exposure = design.poisson_rows()
    glm = sm.GLM(y, X, family=sm.families.Poisson(), exposure=exposure).fit(tol=1e-13)
    assert result.converged
    np.testing.assert_allclose(result.theta, glm.params, rtol=0, atol=1e-6)
    np.testing.assert_allclose(result.se, glm.bse, rtol=1e-6)
    log_exposure_of_events = np.log(exposure[y > 0]).sum()
    assert result.loglik == pytest.approx(glm.llf - log_exposure_of_events, abs=1e-6)
    assert result.n_events == int(y.sum())


def test_score_and_hessian_agree_with_finite_differences(design):
    theta = THETA + np.array([0.1, -0.2, 0.03, 0.05, -0.02, 0.3])
    h = 1e-5
    eye = np.eye(len(theta))
    fd_grad = [
        (loglike(theta + h * e, design) - loglike(theta - h * e, design)) / (2 * h) for e in eye
    ]
    np.testing.assert_allclose(score(theta, design), fd_grad, rtol=1e-6, atol=1e-4)
    fd_hess = np.array(
        [(score(theta + h * e, design) - score(theta - h * e, design)) / (2 * h) for e in eye]
    )
    np.testing.assert_allclose(hessian(theta, design), fd_hess, rtol=1e-6, atol=1e-4)
    np.testing.assert_allclose(hessian(theta, design), hessian(theta, design).T)
    assert np.all(np.linalg.eigvalsh(hessian(theta, design)) < 0)  # concave


def test_long_log_recovers_known_theta_within_three_standard_errors(long_log):
    trials, trust = long_log
    result = fit_brem(build_design(trials, trust))
    z = (result.theta - THETA) / result.se
    assert result.converged and np.all(np.abs(z) < 3), z
    assert np.all(result.se < 0.2)


def test_equal_reported_trust_is_not_identifiable(practice):
    trials, _ = practice
    trust = {t.trial: {"R1": 0.6, "R2": 0.6} for t in trials}
    with pytest.raises(NotIdentifiableError, match="trust not identifiable") as info:
        fit_brem(build_design(trials, trust))
    assert info.value.statistic == "trust"
    # also with a prior: the model refuses rather than returning the prior's trust
    with pytest.raises(NotIdentifiableError):
        fit_brem(build_design(trials, trust), tau=1.0)


def test_ridge_prior_gives_the_map_with_penalised_standard_errors(design):
    mle = fit_brem(design)
    pop = THETA + 0.5
    for tau in (1.0, 100.0):
        result = fit_brem(design, theta_pop=pop, tau=tau)
        g = score(result.theta, design) - tau * (result.theta - pop)
        assert np.max(np.abs(g)) < 1e-8
        penalised = hessian(result.theta, design) - tau * np.eye(6)
        np.testing.assert_allclose(
            result.se, np.sqrt(np.diag(np.linalg.inv(-penalised))), rtol=1e-10
        )
        assert np.all(result.se < mle.se)
        assert result.loglik == pytest.approx(loglike(result.theta, design))
    # a huge precision pins theta to theta_pop
    pinned = fit_brem(design, theta_pop=pop, tau=1e12)
    np.testing.assert_allclose(pinned.theta, pop, atol=1e-5)


def test_no_instruct_events_is_separation():
    E = RelationalEvent
    events = tuple(E(t, "H", r, "inquire") for t, r in [(1, "R1"), (2, "R2"), (4, "R1"), (7, "R2")])
    trials = [TrialLog("1", 0.0, 10.0, events), TrialLog("2", 0.0, 10.0, events)]
    trust = {"1": {"R1": 0.2, "R2": 0.8}, "2": {"R1": 0.7, "R2": 0.4}}
    design = build_design(trials, trust, robots=("R1", "R2"))
    with pytest.raises(SeparationError, match="no instruct events") as info:
        fit_brem(design)
    assert info.value.statistic == "baseline_instruct"


def test_constant_statistic_is_not_identifiable():
    E = RelationalEvent
    events = (
        E(1, "H", "R1", "inquire"),
        E(40, "H", "R2", "instruct"),
        E(80, "H", "R1", "instruct"),
    )
    trials = [TrialLog("1", 0.0, 100.0, events)]
    design = build_design(trials, {"1": {"R1": 0.2, "R2": 0.8}})
    with pytest.raises(NotIdentifiableError, match="reciprocity"):  # no robot ever replies
        fit_brem(design)


def test_empty_risk_set():
    design = build_design(
        [TrialLog("1", 0.0, 10.0)], {"1": {"R1": 0.2, "R2": 0.8}}, robots=("R1", "R2")
    )
    with pytest.raises(EmptyRiskSetError):
        fit_brem(design)


def test_non_convergence_raises_or_warns(design):
    with pytest.raises(ConvergenceError) as info:
        fit_brem(design, max_iter=1)
    assert info.value.result is not None and not info.value.result.converged
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = fit_brem(design, max_iter=1, on_nonconvergence="warn")
    assert not result.converged and any(issubclass(w.category, ConvergenceWarning) for w in caught)
    assert np.all(np.isfinite(result.theta)) and np.all(np.isfinite(result.se))


def test_newton_halves_steps_and_reports_iterations():
    # f(x) = -log(cosh(x)): Newton overshoots from x0 = 2 without step halving
    f = lambda x: -float(np.log(np.cosh(x[0])))  # noqa: E731
    g = lambda x: np.array([-np.tanh(x[0])])  # noqa: E731
    h = lambda x: np.array([[-(1 - np.tanh(x[0]) ** 2)]])  # noqa: E731
    res = newton(f, g, h, np.array([2.0]))
    assert res.converged and abs(res.params[0]) < 1e-8 and res.iterations > 1


def test_fit_result_json_keys(design):
    out = fit_brem(design).to_dict()
    assert list(out) == ["theta", "se", "loglik", "converged", "iterations", "events"]
    assert (
        list(out["theta"])
        == list(out["se"])
        == [
            "baseline_inquire",
            "baseline_instruct",
            "inertia",
            "reciprocity",
            "command",
            "trust",
        ]
    )


def test_overflowing_theta_gives_minus_inf_or_an_error_never_nan(design):
    huge = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2000.0])
    assert loglike(huge, design) == -np.inf
    from app.trust.errors import NumericalError

    with pytest.raises(NumericalError):
        score(huge, design)
    with pytest.raises(NumericalError):
        hessian(huge, design)


def test_fit_with_ties_and_events_at_the_start_solves_the_definition_score():
    """With ties no GLM reference exists (zero exposure); the MLE must zero the score of the
    likelihood computed straight from the definition (finite differences)."""
    from app.trust.simulate import simulate_trial

    from .conftest import definition_loglik

    rng = np.random.default_rng(11)
    theta = np.array([-1.0, -1.4, 0.05, -0.1, 0.05, -1.0])
    trials, trust = [], {}
    for i, g in enumerate([{"R1": 0.9, "R2": 0.2}, {"R1": 0.1, "R2": 0.7}] * 3):
        sim = simulate_trial(theta, g, rng, trial=str(i), end=40.0)
        rounded = tuple(  # times to 0.5 s: ties, and events at the trial start
            RelationalEvent(float(np.floor(e.time * 2) / 2), e.sender, e.receiver, e.type)
            for e in sim.events
        )
        trials.append(TrialLog(str(i), 0.0, 40.0, rounded))
        trust[str(i)] = g
    design = build_design(trials, trust)
    assert np.any((design.exposure == 0) & (design.y > 0))  # ties present
    assert any(e.time == 0.0 and e.sender == "H" for t in trials for e in t.events)
    result = fit_brem(design)

    def total(th):
        return sum(definition_loglik(th, t, trust[t.trial]) for t in trials)

    assert result.loglik == pytest.approx(total(result.theta), rel=1e-12)
    h = 1e-6
    grad = [
        (total(result.theta + h * e) - total(result.theta - h * e)) / (2 * h) for e in np.eye(6)
    ]
    np.testing.assert_allclose(grad, 0.0, atol=1e-5)


def test_a_separating_statistic_raises_separation_error_not_nan():
    """All events fall where `command` is 0 while time at risk has command 1: its MLE is -inf."""
    from app.trust.design import Design

    rng = np.random.default_rng(0)
    n = 400
    kind = np.arange(n) % 2
    command = (np.arange(n) // 2) % 2
    X = np.column_stack(
        [
            1 - kind,
            kind,
            rng.uniform(0, 1, n),
            rng.uniform(0, 1, n),
            command,
            rng.choice([0.2, 0.8], n),
        ]
    )
    y = ((command == 0) & (rng.uniform(size=n) < 0.5)).astype(float)
    design = Design(
        X=X,
        exposure=np.ones(n),
        y=y,
        row_trial=np.zeros(n, dtype=np.int64),
        trials=("1",),
        robots=("R1", "R2"),
        trust={"1": {"R1": 0.2, "R2": 0.8}},
        n_events=int(y.sum()),
    )
    with pytest.raises(SeparationError, match="command diverges") as info:
        fit_brem(design)
    assert info.value.statistic == "command"
    result = fit_brem(design, tau=1.0)  # a prior keeps it finite
    assert np.all(np.isfinite(result.theta)) and result.theta[4] < -1
