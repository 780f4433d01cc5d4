"""FilterSettings: the one definition of the online filter's settings, and the filter it builds."""

import numpy as np
import pydantic
import pytest

from app.study.protocol import TrustModelSettings
from app.trust.filter import TrustFilter
from app.trust.model import ModelSpec
from app.trust.settings import FilterSettings
from app.trust.simulate import simulate_trial
from tests.autonomy.test_loop import THETA  # trust strongly lowers the command rates


def posteriors(filt, trial):
    filt.start_trial("1", 0.0, {"R1": 0.9, "R2": 0.8})
    out = []
    for t in (10.0, 20.0, 30.0):
        for e in trial.events:
            if t - 10.0 < e.time <= t:
                filt.add(e)
        out += [r.posterior for r in filt.end_window(t)]
    return np.array(out)


def test_the_filter_it_builds_is_the_filter_of_its_values():
    trial = simulate_trial(
        np.array(list(THETA.values())), lambda t: {"R1": 0.3, "R2": 0.8},
        np.random.default_rng(3), end=30.0,
    )  # fmt: skip
    ts = FilterSettings(memory=20.0, drift=0.1, drift_model="mixture", drift_sd=0.08,
                        risk="cvar:0.2", prior_sd=0.2)  # fmt: skip
    by_hand = TrustFilter(
        THETA, memory=20.0, drift=0.1, prior="reported", risk="cvar:0.2", carry_over=True,
        prior_sd=0.2, model=ModelSpec(), drift_model="mixture", drift_sd=0.08,
    )  # fmt: skip
    built = ts.make_filter(THETA)
    assert built.carry_over and not ts.make_filter(THETA, carry_over=False).carry_over
    np.testing.assert_array_equal(posteriors(built, trial), posteriors(by_hand, trial))
    assert posteriors(built, trial).shape == (6, 11)


def test_a_protocols_trust_block_is_filter_settings_plus_the_grounding_fit():
    ts = TrustModelSettings(window=5.0, effects="type_specific", statistics=("refusal",))
    assert isinstance(ts, FilterSettings)
    alone = ts.filter_settings()
    assert type(alone) is FilterSettings
    assert alone.model_dump() == {n: getattr(ts, n) for n in FilterSettings.model_fields}
    assert alone.model() == ModelSpec("type_specific", ("refusal",))
    assert set(TrustModelSettings.model_fields) - set(FilterSettings.model_fields) == {
        "theta_pop", "theta_pop_source", "ridge_tau", "max_se", "min_commands", "dynamics",
        "dynamics_free",
    }  # fmt: skip


@pytest.mark.parametrize(
    "bad", [{"drift": 1.5}, {"window": 0}, {"statistics": ("gossip",)}, {"risk": "max"},
            {"prior": "flat"}, {"shape": 1}],
)  # fmt: skip
def test_bad_settings_are_refused(bad):
    with pytest.raises(pydantic.ValidationError):
        FilterSettings(**bad)
