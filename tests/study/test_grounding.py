"""Grounding: theta* from practice when the fit is trustworthy, theta_pop otherwise (recorded)."""

import numpy as np
import pytest

from app.study.grounding import FIT, THETA_POP, ground
from app.study.protocol import TrustModelSettings
from app.trust.design import TrialLog
from app.trust.events import RelationalEvent
from app.trust.simulate import simulate_trial
from app.trust.statistics import STATISTIC_NAMES

TRUTH = np.array([-2.0, -2.3, 0.05, 0.02, -0.05, -1.5])
REPORTED = {"R1": 0.9, "R2": 0.1}


def practice(n_trials=4, reported=REPORTED, seed=1):
    rng = np.random.default_rng(seed)
    return [simulate_trial(TRUTH, reported, rng, trial=f"p{i}") for i in range(n_trials)]


ML = TrustModelSettings(ridge_tau=None)  # maximum likelihood, no prior


def test_a_good_practice_is_fitted():
    result = ground(practice(), REPORTED, ML)
    assert result.source == FIT, result.reason
    assert "maximum likelihood" in result.reason
    theta = np.array([result.theta[n] for n in STATISTIC_NAMES])
    se = np.array([result.fit["se"][n] for n in STATISTIC_NAMES])
    assert np.all(np.abs(theta - TRUTH) < 4 * se)
    assert result.n_commands > 50 and result.reported == REPORTED


def test_equal_reported_trust_falls_back_with_the_reason():
    equal = {"R1": 0.5, "R2": 0.5}
    result = ground(practice(reported=equal), equal, ML)
    assert result.source == THETA_POP
    assert "not identifiable" in result.reason
    assert result.theta == TrustModelSettings().theta_pop


def test_too_few_commands_fall_back():
    trial = TrialLog("p0", 0.0, 100.0, (RelationalEvent(5.0, "H", "R1", "inquire"),))
    result = ground([trial], REPORTED, TrustModelSettings())
    assert result.source == THETA_POP and "only 1 practice commands" in result.reason
    assert ground([], REPORTED, TrustModelSettings()).source == THETA_POP


def test_no_instructions_is_a_failed_fit():
    rng = np.random.default_rng(3)
    theta = TRUTH.copy()
    theta[1] = -40.0  # never instruct
    trials = [simulate_trial(theta, REPORTED, rng, trial=f"p{i}") for i in range(2)]
    result = ground(trials, REPORTED, ML)
    assert result.source == THETA_POP and result.reason.startswith("fit failed")


def test_a_fit_with_large_standard_errors_is_not_used():
    result = ground(practice(n_trials=1), REPORTED, TrustModelSettings(max_se=0.01, ridge_tau=None))
    assert result.source == THETA_POP
    assert "standard error" in result.reason and result.fit is not None


def test_by_default_a_single_practice_without_an_inquiry_is_a_map_fit_not_a_separation():
    rng = np.random.default_rng(3)
    theta = TRUTH.copy()
    theta[0] = -40.0  # never inquire: maximum likelihood separates
    trials = [simulate_trial(theta, REPORTED, rng, trial="p0")]
    assert not any(e.type == "inquire" for e in trials[0].events)
    ml = ground(trials, REPORTED, ML)
    assert ml.source == THETA_POP and ml.reason.startswith("fit failed")
    result = ground(trials, REPORTED, TrustModelSettings())
    assert TrustModelSettings().ridge_tau == 1.0
    assert result.source == FIT and "MAP fit (ridge tau=1)" in result.reason
    # the inquiry baseline, which the data cannot pin, stays near theta_pop's
    pop = TrustModelSettings().theta_pop["baseline_inquire"]
    assert abs(result.theta["baseline_inquire"] - pop) < 3.0


def test_a_ridge_gives_a_map_fit_between_data_and_theta_pop():
    settings = TrustModelSettings(ridge_tau=1.0)
    result = ground(practice(), REPORTED, settings)
    assert result.source == FIT and "MAP" in result.reason
    assert result.to_dict()["source"] == FIT


@pytest.mark.parametrize("bad", [{"R1": 0.5}, {}])
def test_missing_reported_trust_is_an_error(bad):
    with pytest.raises(KeyError):
        ground(practice(1), bad, TrustModelSettings())


def test_per_trial_reported_trust_is_used_when_probed():
    trials = practice(n_trials=3)
    per_trial = {t.trial: {"R1": 0.9, "R2": 0.1} for t in trials[:2]}
    # equal overall reports would be unidentifiable; the probes make trust vary
    result = ground(trials, {"R1": 0.5, "R2": 0.5}, TrustModelSettings(), per_trial=per_trial)
    assert result.source == FIT, result.reason
