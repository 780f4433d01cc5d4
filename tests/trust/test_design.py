"""Intervals, censoring, ties and an event at the trial start (SPEC §3)."""

import numpy as np
import pytest

from app.trust.design import TrialLog, build_design
from app.trust.events import RelationalEvent
from app.trust.fit import loglike

from .conftest import THETA, definition_loglik

E = RelationalEvent


def test_loglik_equals_the_definition_on_simulated_trials(practice):
    trials, trust = practice
    for trial in trials[:3]:
        design = build_design([trial], {trial.trial: trust[trial.trial]})
        assert loglike(THETA, design) == pytest.approx(
            definition_loglik(THETA, trial, trust[trial.trial]), rel=1e-12, abs=1e-9
        )


def test_intervals_ties_and_event_at_trial_start():
    events = (
        E(0.0, "H", "R1", "inquire"),  # at the trial start: zero-length (0, 0], empty statistics
        E(1.0, "R1", "H", "report"),
        E(2.5, "H", "R2", "instruct"),
        E(2.5, "H", "R2", "instruct"),  # a tie: zero-length interval, scored after the first
        E(2.5, "H", "R1", "inquire"),  # a triple tie
        E(4.0, "R2", "H", "refuse"),
    )
    trial = TrialLog("1", 0.0, 10.0, events)
    trust = {"1": {"R1": 0.3, "R2": 0.6}}
    design = build_design([trial], trust)
    assert design.n_events == 4
    # exposure: intervals (0,0] (0,1] (1,2.5] (2.5,2.5] x2 (2.5,4] and the censored (4,10]
    assert design.exposure.sum() == pytest.approx(4 * 10.0)
    assert sorted(set(design.exposure)) == [0.0, 1.0, 1.5, 6.0]
    # the event at the trial start is scored with zero endogenous statistics
    first = design.X[(design.y == 1) & (design.exposure == 0)][0]
    np.testing.assert_array_equal(first, [1, 0, 0, 0, 0, 0.3])
    # the second tied instruct sees the first one (inertia 1, command 1)
    tied = design.X[(design.y == 1) & (design.exposure == 0) & (design.X[:, 1] == 1)]
    np.testing.assert_array_equal(tied[0], [0, 1, 1, 0, 1, 0.6])
    for theta in (THETA, np.array([0.1, -0.3, 0.2, 0.5, -0.4, 1.0])):
        assert loglike(theta, design) == pytest.approx(
            definition_loglik(theta, trial, trust["1"]), rel=1e-13
        )


def test_censored_tail_counts_and_empty_trial():
    trial = TrialLog("1", 5.0, 20.0, (E(6.0, "H", "R1", "inquire"),))
    design = build_design([trial], {"1": {"R1": 0.5}}, robots=("R1",))
    # (5, 6] with no history then the censored tail (6, 20] with inertia 1
    ll = -1.0 * 2 * np.exp(0.0) + 0.0 - 14.0 * (np.exp(0.7) + np.exp(0.0))
    theta = np.array([0.0, 0.0, 0.7, 0.0, 0.0, 0.0])
    assert loglike(theta, design) == pytest.approx(ll)
    empty = build_design([TrialLog("2", 0.0, 3.0)], {"2": {"R1": 0.5}}, robots=("R1",))
    assert empty.n_events == 0 and empty.exposure.sum() == pytest.approx(6.0)


def test_trial_log_refuses_events_out_of_order_or_outside():
    with pytest.raises(ValueError, match="before"):
        TrialLog("1", 0.0, 10.0, (E(2.0, "H", "R1", "inquire"), E(1.0, "H", "R1", "inquire")))
    with pytest.raises(ValueError, match="before the trial start"):
        TrialLog("1", 3.0, 10.0, (E(2.0, "H", "R1", "inquire"),))
    with pytest.raises(ValueError, match="after the trial end"):
        TrialLog("1", 0.0, 10.0, (E(12.0, "H", "R1", "inquire"),))
