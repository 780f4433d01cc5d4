"""Grounding: fit on practice trials or fall back to theta_pop with the reason; package API."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import app.trust as trust_api
from app.trust.design import build_design
from app.trust.events import EVENT_TYPES, RelationalEvent
from app.trust.fit import fit_brem
from app.trust.grounding import fit_trials, ground
from app.trust.statistics import StatisticsTracker

from .conftest import ROBOTS, THETA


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


@settings(max_examples=100, deadline=None)
@given(
    raw=st.lists(
        st.tuples(
            st.integers(0, 300),
            st.sampled_from(("H", *ROBOTS)),
            st.sampled_from(("H", *ROBOTS)),
            st.sampled_from(EVENT_TYPES),
            st.sampled_from([1.0, 0.5, 2.0]),
        ),
        max_size=40,
    )
)
def test_linear_predictors_equal_endogenous_times_theta(raw):
    tracker = StatisticsTracker(ROBOTS, memory=10.0)
    for t, s, r, k, w in sorted(raw, key=lambda x: x[0]):
        tracker.add(RelationalEvent(t / 10, s, r, k, w))
        np.testing.assert_allclose(
            tracker.linear_predictors(THETA[:5]), tracker.endogenous() @ THETA[:5], atol=1e-12
        )
