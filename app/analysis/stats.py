"""SPEC §5's analysis, as pure functions of per-participant measures; scipy for every test.

Per condition: mean and SD (over participants) of each measure. Per pair of conditions and
measure, on the participants with a value in both:

- the paper's two-sample t-test on participant means (``scipy.stats.ttest_ind``, equal
  variances; df = 2N − 2 for N participants per condition);
- the paired t-test (``scipy.stats.ttest_rel``, df = N − 1), with Cohen's d_z = mean(diff) /
  SD(diff) and its 95% CI from the noncentral t distribution (the exact interval:
  ``scipy.stats.nct`` inverted for the noncentrality, divided by sqrt(N));
- for Likert items, the Wilcoxon signed-rank test (``scipy.stats.wilcoxon``).

Preferences: the binomial test against 1/2 (``scipy.stats.binomtest``) with two conditions, a
chi-square goodness-of-fit test against equal shares (``scipy.stats.chisquare``) with more.

Nothing here returns NaN: where a test cannot be computed (fewer than two participants, no
variance, all differences zero, a condition without data) the result carries ``note``, a
sentence saying why, and empty numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from itertools import combinations
from typing import Any

import numpy as np
from scipy import optimize, stats

OBJECTIVE = ("success_rate", "duration", "commands")
MEASURE_TITLES = {
    "success_rate": "success rate",
    "duration": "duration of successful games (s)",
    "commands": "commands per game",
}


@dataclass(frozen=True)
class Descriptive:
    measure: str
    condition: str
    n: int
    mean: float | None
    sd: float | None  # sample SD (ddof = 1); None for n < 2
    missing: tuple[str, ...] = ()  # participant codes without a value


@dataclass(frozen=True)
class TestResult:
    measure: str
    test: str  # "paired t", "two-sample t", "wilcoxon", "binomial", "chi-square"
    condition_a: str
    condition_b: str
    n: int
    statistic: float | None = None
    df: float | None = None
    p: float | None = None
    effect: float | None = None  # d_z for the paired t
    ci_low: float | None = None
    ci_high: float | None = None
    mean_a: float | None = None
    mean_b: float | None = None
    note: str = ""
    dropped: tuple[str, ...] = ()  # participants without a value in one of the two

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["dropped"] = list(self.dropped)
        return d


@dataclass
class Measures:
    """values[measure][condition][participant] = value (None: no value)."""

    conditions: tuple[str, ...]
    participants: tuple[str, ...]
    values: dict[str, dict[str, dict[str, float | None]]] = field(default_factory=dict)
    likert: tuple[str, ...] = ()  # measures analysed with Wilcoxon too

    def series(self, measure: str, condition: str) -> dict[str, float | None]:
        return self.values.get(measure, {}).get(condition, {})


def _finite(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def describe(m: Measures) -> list[Descriptive]:
    out = []
    for measure in m.values:
        for c in m.conditions:
            series = m.series(measure, c)
            present = [float(v) for p in m.participants if (v := series.get(p)) is not None]
            missing = tuple(p for p in m.participants if series.get(p) is None)
            n = len(present)
            mean = float(np.mean(present)) if n else None
            sd = float(np.std(present, ddof=1)) if n >= 2 else None
            out.append(Descriptive(measure, c, n, mean, sd, missing))
    return out


def dz_confidence(t: float, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact CI of d_z: the noncentralities whose t distribution puts `t` at the tails.

    ``nct.cdf(t, df, ncp)`` falls with ncp: the lower bound solves cdf = 1 − tail below t, the
    upper cdf = tail above t; each bracket widens from t until the sign changes (staying out of
    the far tails, where the cdf's series lose precision).
    """
    df = n - 1
    tail = (1 - level) / 2

    def bound(q: float, direction: float) -> float:
        def f(ncp: float) -> float:
            return float(stats.nct.cdf(t, df, ncp)) - q

        step = 1.0
        while f(t + direction * step) * f(t) > 0:
            step *= 2
            if step > 1e4:
                raise ArithmeticError(f"no confidence bound for d_z at t = {t}")
        a, b = sorted((t, t + direction * step))
        return float(optimize.brentq(f, a, b, xtol=1e-12))

    root = math.sqrt(n)
    return bound(1 - tail, -1.0) / root, bound(tail, 1.0) / root


def _pairs(
    m: Measures, measure: str, a: str, b: str, test: str
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The values of the participants with both conditions, and the fields every pairwise
    result carries (measure, test, conditions, n, the participants dropped, the two means)."""
    sa, sb = m.series(measure, a), m.series(measure, b)
    both = [p for p in m.participants if sa.get(p) is not None and sb.get(p) is not None]
    x = np.array([float(sa[p]) for p in both])  # type: ignore[arg-type]
    y = np.array([float(sb[p]) for p in both])  # type: ignore[arg-type]
    base: dict[str, Any] = {
        "measure": measure,
        "test": test,
        "condition_a": a,
        "condition_b": b,
        "n": len(both),
        "dropped": tuple(p for p in m.participants if p not in both),
    }
    if both:
        base |= {"mean_a": float(x.mean()), "mean_b": float(y.mean())}
    return x, y, base


def _too_few(base: dict[str, Any], name: str) -> TestResult | None:
    """The result saying why a t-test was not computed, when fewer than two participants have
    both conditions; else None."""
    n = base["n"]
    if n >= 2:
        return None
    return TestResult(**base, note=f"{name} not computed: {n} participant(s) with both conditions")


def paired_t(m: Measures, measure: str, a: str, b: str) -> TestResult:
    x, y, base = _pairs(m, measure, a, b, "paired t")
    if (few := _too_few(base, "paired t-test")) is not None:
        return few
    diff = x - y
    if np.ptp(diff) == 0:
        return TestResult(
            **base,
            note=f"paired t-test not computed: every difference is {diff[0]:g} (no variance)",
        )
    r = stats.ttest_rel(x, y)
    t = float(r.statistic)
    if not math.isfinite(t):  # differences equal but for rounding: no variance to speak of
        return TestResult(
            **base,
            note="paired t-test not computed: the differences vary by less than the "
            "floating-point precision (no variance)",
        )
    dz = float(diff.mean() / diff.std(ddof=1))
    note = ""
    try:
        low, high = dz_confidence(t, base["n"])
    except (ArithmeticError, ValueError):  # |t| so large that the noncentral t has no tails
        low = high = None
        note = f"no exact confidence interval for d_z at t = {t:g}"
    return TestResult(
        **base,
        statistic=t,
        df=float(r.df),
        p=float(r.pvalue),
        effect=dz,
        ci_low=low,
        ci_high=high,
        note=note,
    )


def two_sample_t(m: Measures, measure: str, a: str, b: str) -> TestResult:
    """The paper's test: the participants' means per condition as two samples (df = 2N − 2)."""
    x, y, base = _pairs(m, measure, a, b, "two-sample t")
    if (few := _too_few(base, "two-sample t-test")) is not None:
        return few
    if np.ptp(x) == 0 and np.ptp(y) == 0:
        return TestResult(
            **base, note="two-sample t-test not computed: no variance in either condition"
        )
    r = stats.ttest_ind(x, y, equal_var=True)
    if not math.isfinite(float(r.statistic)):
        return TestResult(
            **base,
            note="two-sample t-test not computed: the values vary by less than the "
            "floating-point precision (no variance)",
        )
    return TestResult(**base, statistic=float(r.statistic), df=float(r.df), p=float(r.pvalue))


def wilcoxon(m: Measures, measure: str, a: str, b: str) -> TestResult:
    x, y, base = _pairs(m, measure, a, b, "wilcoxon")
    if base["n"] < 1 or not np.any(x != y):
        what = (
            "no participant with both conditions" if base["n"] < 1 else "every difference is zero"
        )
        return TestResult(**base, note=f"Wilcoxon signed-rank test not computed: {what}")
    r = stats.wilcoxon(x, y)
    p = _finite(r.pvalue)
    note = "" if p is not None else "Wilcoxon signed-rank test: no finite p-value for these data"
    return TestResult(**base, statistic=_finite(r.statistic), p=p, note=note)


def preference_test(
    preferences: Mapping[str, str | None], conditions: Sequence[str]
) -> tuple[dict[str, int], TestResult]:
    counts = {c: 0 for c in conditions}
    for v in preferences.values():
        if v in counts:
            counts[v] += 1
    n = sum(counts.values())
    missing = tuple(p for p, v in preferences.items() if v not in counts)
    if len(conditions) < 2:
        return counts, TestResult(
            "preference",
            "binomial",
            "",
            "",
            n,
            note="one condition only: no preference test",
            dropped=missing,
        )
    if n == 0:
        return counts, TestResult(
            "preference",
            "binomial",
            conditions[0],
            conditions[1],
            0,
            note="no preference answers",
            dropped=missing,
        )
    if len(conditions) == 2:
        a, b = conditions
        r = stats.binomtest(counts[a], n, 0.5)
        return counts, TestResult(
            "preference",
            "binomial",
            a,
            b,
            n,
            statistic=float(r.statistic),
            p=float(r.pvalue),
            dropped=missing,
        )
    r = stats.chisquare([counts[c] for c in conditions])
    return counts, TestResult(
        "preference",
        "chi-square",
        "|".join(conditions),
        "",
        n,
        statistic=float(r.statistic),
        df=float(len(conditions) - 1),
        p=_finite(r.pvalue),
        dropped=missing,
    )


def compare(m: Measures) -> list[TestResult]:
    out: list[TestResult] = []
    for measure in m.values:
        for a, b in combinations(m.conditions, 2):
            out.append(two_sample_t(m, measure, a, b))
            out.append(paired_t(m, measure, a, b))
            if measure in m.likert:
                out.append(wilcoxon(m, measure, a, b))
    return out


def stars(p: float | None) -> str:
    if p is None:
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else "n.s."


__all__ = [
    "OBJECTIVE",
    "Descriptive",
    "Measures",
    "TestResult",
    "compare",
    "describe",
    "dz_confidence",
    "paired_t",
    "preference_test",
    "stars",
    "two_sample_t",
    "wilcoxon",
]
