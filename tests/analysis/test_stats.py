"""The pairwise tests of ``app.analysis.stats`` against scipy on random data, and what they say
when they cannot be computed."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as scipy_stats

from app.analysis.stats import Measures, paired_t, two_sample_t, wilcoxon

values = st.lists(
    st.tuples(st.floats(0, 100, allow_nan=False), st.floats(0, 100, allow_nan=False)),
    min_size=3,
    max_size=12,
)


def _measures(pairs: list[tuple[float | None, float | None]]) -> Measures:
    codes = tuple(f"p{i}" for i in range(len(pairs)))
    return Measures(
        conditions=("a", "b"),
        participants=codes,
        values={
            "m": {
                "a": {c: x for c, (x, _) in zip(codes, pairs, strict=True)},
                "b": {c: y for c, (_, y) in zip(codes, pairs, strict=True)},
            }
        },
    )


@settings(max_examples=40, deadline=None)
@given(values)
def test_paired_and_two_sample_t_equal_scipy(pairs):
    x, y = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    m = _measures(pairs)
    with warnings.catch_warnings():
        # scipy's own "precision loss" warning on near-degenerate samples (the reference
        # below gives it too); what is compared is the numbers
        warnings.simplefilter("ignore", RuntimeWarning)
        paired, two = paired_t(m, "m", "a", "b"), two_sample_t(m, "m", "a", "b")
    assert (paired.n, two.n) == (len(pairs), len(pairs))
    assert paired.mean_a == pytest.approx(x.mean()) and two.mean_b == pytest.approx(y.mean())
    if np.ptp(x - y) > 1e-9 * max(1.0, np.abs(x - y).max()):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ref = scipy_stats.ttest_rel(x, y)
        if np.isfinite(ref.statistic):
            assert paired.statistic == pytest.approx(ref.statistic, rel=1e-9)
            assert paired.p == pytest.approx(ref.pvalue, rel=1e-9, abs=1e-300)
            assert paired.df == len(pairs) - 1
        else:  # equal differences but for rounding: a note, never inf or NaN
            assert paired.statistic is None and "not computed" in paired.note
    if np.ptp(x) > 0 or np.ptp(y) > 0:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ref = scipy_stats.ttest_ind(x, y, equal_var=True)
        if np.isfinite(ref.statistic):
            assert two.statistic == pytest.approx(ref.statistic, rel=1e-9)
            assert two.df == 2 * len(pairs) - 2
        else:
            assert two.statistic is None and "not computed" in two.note


def test_too_few_participants_give_a_note_and_no_numbers():
    m = _measures([(1.0, 2.0), (3.0, None), (None, 4.0)])
    for result, name in (
        (paired_t(m, "m", "a", "b"), "paired t-test"),
        (two_sample_t(m, "m", "a", "b"), "two-sample t-test"),
    ):
        assert result.n == 1 and result.dropped == ("p1", "p2")
        assert (result.mean_a, result.mean_b) == (1.0, 2.0)
        assert result.statistic is None and result.p is None
        assert result.note == f"{name} not computed: 1 participant(s) with both conditions"
    none = _measures([(1.0, None), (None, 2.0)])
    assert wilcoxon(none, "m", "a", "b").note == (
        "Wilcoxon signed-rank test not computed: no participant with both conditions"
    )
    assert paired_t(none, "m", "a", "b").mean_a is None


def test_a_t_too_large_for_an_exact_interval_gives_its_effect_and_a_note():
    """Differences equal to within 1e-7: t is about 2.4e7, the noncentral t has no tails to
    invert, and the result says so instead of giving an interval (never NaN)."""
    paired = paired_t(_measures([(2.0, 1.0), (3.0 + 1e-7, 2.0), (4.0, 3.0 + 1e-7), (5.0, 4.0)]),
                      "m", "a", "b")  # fmt: skip
    assert paired.statistic == pytest.approx(2.449489746791961e7, rel=1e-6)
    assert paired.effect == pytest.approx(paired.statistic / 2.0)  # d_z = t / sqrt(n)
    assert (paired.ci_low, paired.ci_high, paired.effect_name) == (None, None, "d_z")
    assert paired.note == f"no exact confidence interval for d_z at t = {paired.statistic:g}"
    two = two_sample_t(_measures([(1e6, 0.0), (1e6 + 1e-4, 1e-4), (1e6 - 1e-4, -1e-4)]),
                       "m", "a", "b")  # fmt: skip
    assert (two.ci_low, two.ci_high, two.effect_name) == (None, None, "d")
    assert two.note == f"no exact confidence interval for d at t = {two.statistic:g}"
    assert two.effect == pytest.approx(1e6 / 1e-4, rel=1e-3)
