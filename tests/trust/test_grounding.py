"""Grounding: fit on practice trials or fall back to theta_pop with the reason; package API."""

import numpy as np

import app.trust as trust_api
from app.trust.design import build_design
from app.trust.fit import fit_brem
from app.trust.grounding import fit_trials, ground

from .conftest import THETA


def test_ground_fits_when_it_can(practice):
    trials, trust = practice
    g = ground(trials, trust, THETA)
    assert g.source == "fit" and g.fit is not None and g.fit.converged
    expected = fit_brem(build_design(trials, trust))
    np.testing.assert_allclose(list(g.theta.values()), expected.theta)


def test_ground_falls_back_with_the_reason(practice):
    trials, _ = practice
    g = ground(trials, {"R1": 0.5, "R2": 0.5}, THETA)
    assert g.source == "theta_pop" and g.fit is None
    assert "trust not identifiable" in g.reason
    np.testing.assert_allclose(list(g.theta.values()), THETA)
    assert ground([], {"R1": 0.1, "R2": 0.9}, THETA).source == "theta_pop"


def test_fit_trials_accepts_one_trust_per_robot(practice):
    trials, _ = practice
    one = {"R1": 0.9, "R2": 0.2}
    result = fit_trials(trials[:1], one, theta_pop=THETA, tau=2.0)
    assert result.converged and result.tau == 2.0


def test_package_exports_lazily():
    assert trust_api.TrustFilter.__name__ == "TrustFilter"
    assert trust_api.STATISTIC_NAMES[-1] == "trust"
