"""SPEC §5's analysis, as pure functions of per-participant measures; scipy for every test.

Per condition: mean and SD (over participants) of each measure. Per pair of conditions and
measure, on the participants with a value in both:

- the paper's two-sample t-test on participant means (``scipy.stats.ttest_ind``, equal
  variances; df = 2N − 2 for N participants per condition), with Cohen's d (pooled SD) and its
  exact CI — the paper's replication only: the design is within-subject;
- the paired t-test (``scipy.stats.ttest_rel``, df = N − 1), with Cohen's d_z = mean(diff) /
  SD(diff) and its 95% CI from the noncentral t distribution (the exact interval:
  ``scipy.stats.nct`` inverted for the noncentrality, divided by sqrt(N));
- for Likert items, the Wilcoxon signed-rank test (``scipy.stats.wilcoxon``) with the
  matched-pairs rank-biserial correlation and its percentile-bootstrap CI.

Preferences: the binomial test against 1/2 (``scipy.stats.binomtest``) with the proportion and
its Clopper–Pearson interval, with two conditions; a chi-square goodness-of-fit test against
equal shares (``scipy.stats.chisquare``) with Cohen's w and its CI, with more.

Nothing here returns NaN: where a test cannot be computed (fewer than two participants, no
variance, all differences zero, a condition without data) the result carries ``note``, a
sentence saying why, and empty numbers.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from itertools import combinations
from typing import Any

import numpy as np
from scipy import optimize, stats

OBJECTIVE = ("success_rate", "duration", "commands", "commands_per_minute")
MEASURE_TITLES = {
    "success_rate": "success rate",
    "duration": "duration of successful games (s)",
    "commands": "commands per game",
    "commands_per_minute": "commands per minute of game",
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
    effect: float | None = None  # see effect_name
    ci_low: float | None = None  # the effect's 95% confidence interval
    ci_high: float | None = None
    mean_a: float | None = None
    mean_b: float | None = None
    note: str = ""
    dropped: tuple[str, ...] = ()  # participants without a value in one of the two
    effect_name: str = ""  # d_z, d, r_rb, proportion, w, odds ratio, difference
    term: str = ""  # a model's term (GEE: condition, period, game, order)
    family: str = ""  # the multiplicity family (set by app.analysis.multiplicity)
    role: str = ""  # confirmatory | exploratory | replication
    p_adjusted: float | None = None  # within its family, by `correction`
    correction: str = ""
    reject: bool | None = None  # p_adjusted < alpha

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


def ncp_interval(t: float, df: float, level: float = 0.95) -> tuple[float, float]:
    """Exact CI of a t statistic's noncentrality: the ncps whose t distribution puts `t` at
    the tails.

    ``nct.cdf(t, df, ncp)`` falls with ncp: the lower bound solves cdf = 1 − tail below t, the
    upper cdf = tail above t; each bracket widens from t until the sign changes (staying out of
    the far tails, where the cdf's series lose precision).
    """
    tail = (1 - level) / 2

    def bound(q: float, direction: float) -> float:
        def f(ncp: float) -> float:
            return float(stats.nct.cdf(t, df, ncp)) - q

        step = 1.0
        while f(t + direction * step) * f(t) > 0:
            step *= 2
            if step > 1e4:
                raise ArithmeticError(f"no confidence bound for the effect at t = {t}")
        a, b = sorted((t, t + direction * step))
        return float(optimize.brentq(f, a, b, xtol=1e-12))

    return bound(1 - tail, -1.0), bound(tail, 1.0)


def dz_confidence(t: float, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact CI of d_z = t / sqrt(n) (df = n − 1)."""
    low, high = ncp_interval(t, n - 1, level)
    root = math.sqrt(n)
    return low / root, high / root


def d_confidence(t: float, n_a: int, n_b: int, level: float = 0.95) -> tuple[float, float]:
    """Exact CI of Cohen's d (pooled SD) of two samples: d = t · sqrt(1/n_a + 1/n_b)."""
    low, high = ncp_interval(t, n_a + n_b - 2, level)
    scale = math.sqrt(1 / n_a + 1 / n_b)
    return low * scale, high * scale


def rank_biserial(diff: np.ndarray) -> np.ndarray:
    """Matched-pairs rank-biserial correlation (R+ − R−) / (R+ + R−) of differences along the
    last axis, zeros dropped as ``scipy.stats.wilcoxon`` does by default; 0 where every
    difference is zero.

    Zeros are ranked with the others and then subtracted out: they tie at the bottom, so the
    average rank of every non-zero difference is its rank among all minus the number of zeros.
    """
    d = np.atleast_1d(np.asarray(diff, dtype=float))
    ranks = stats.rankdata(np.abs(d), axis=-1)
    zeros = (d == 0).sum(axis=-1, keepdims=True)
    r = np.where(d != 0, ranks - zeros, 0.0)
    total = r.sum(axis=-1)
    signed = (np.sign(d) * r).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(total > 0, signed / np.where(total > 0, total, 1.0), 0.0)
    return out


#: the bootstrap of the rank-biserial correlation's CI: fixed seed, so a report is reproducible
BOOTSTRAP_RESAMPLES = 4999
BOOTSTRAP_SEED = 20240101


def rank_biserial_confidence(diff: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap CI of the rank-biserial correlation (``scipy.stats.bootstrap``
    over participants, a fixed seed)."""
    r = stats.bootstrap(
        (np.asarray(diff, dtype=float),),
        lambda d, axis=-1: rank_biserial(np.moveaxis(d, axis, -1)),
        vectorized=True,
        n_resamples=BOOTSTRAP_RESAMPLES,
        confidence_level=level,
        method="percentile",
        rng=np.random.default_rng(BOOTSTRAP_SEED),
    )
    return float(r.confidence_interval.low), float(r.confidence_interval.high)


def cohens_w_confidence(chi2: float, df: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """CI of Cohen's w = sqrt(χ²/n) by inverting the noncentral χ² in its noncentrality."""
    tail = (1 - level) / 2

    def f(ncp: float, q: float) -> float:
        return (
            float(stats.ncx2.cdf(chi2, df, ncp)) - q
            if ncp > 0
            else float(stats.chi2.cdf(chi2, df)) - q
        )

    def solve(q: float) -> float:
        if f(0.0, q) <= 0:  # even ncp = 0 puts chi2 below this quantile: the bound is 0
            return 0.0
        hi = max(1.0, chi2)
        while f(hi, q) > 0:
            hi *= 2
            if hi > 1e6:
                raise ArithmeticError(f"no confidence bound for w at chi2 = {chi2}")
        return float(optimize.brentq(lambda x: f(x, q), 0.0, hi, xtol=1e-12))

    low, high = solve(1 - tail), solve(tail)
    return math.sqrt(low / n), math.sqrt(high / n)


def _pairs(
    m: Measures, measure: str, a: str, b: str, test: str
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The values of the participants with both conditions, and the fields every pairwise
    result carries (measure, test, conditions, n, the participants dropped, the two means)."""
    sa, sb = m.series(measure, a), m.series(measure, b)
    both = [p for p in m.participants if sa.get(p) is not None and sb.get(p) is not None]
    x = np.array([float(sa[p]) for p in both])  # type: ignore[arg-type]  # both: no None values
    y = np.array([float(sb[p]) for p in both])  # type: ignore[arg-type]  # both: no None values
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



def _t_result(
    base: dict[str, Any],
    r: Any,
    effect: float,
    effect_name: str,
    interval: Callable[[], tuple[float, float]],
) -> TestResult:
    """A t-test's result with its effect size and the effect's exact confidence interval."""
    t = float(r.statistic)
    note = ""
    low: float | None
    high: float | None
    try:
        low, high = interval()
    except (ArithmeticError, ValueError):  # |t| so large that the noncentral t has no tails
        low = high = None
        note = f"no exact confidence interval for {effect_name} at t = {t:g}"
    return TestResult(
        **base,
        statistic=t,
        df=float(r.df),
        p=float(r.pvalue),
        effect=effect,
        ci_low=low,
        ci_high=high,
        note=note,
        effect_name=effect_name,
    )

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
    return _t_result(base, r, dz, "d_z", lambda: dz_confidence(t, base["n"]))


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
    t = float(r.statistic)
    n = base["n"]
    pooled = math.sqrt((x.var(ddof=1) + y.var(ddof=1)) / 2)
    d = float((x.mean() - y.mean()) / pooled)
    return _t_result(base, r, d, "d", lambda: d_confidence(t, n, n))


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
    diff = x - y
    low: float | None
    high: float | None
    if base["n"] >= 2:
        low, high = rank_biserial_confidence(diff)
    else:
        low = high = None
        note = (note + "; " if note else "") + "no confidence interval from one participant"
    return TestResult(
        **base,
        statistic=_finite(r.statistic),
        p=p,
        note=note,
        effect=float(rank_biserial(diff)),
        ci_low=low,
        ci_high=high,
        effect_name="r_rb",
    )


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
        ci = r.proportion_ci(confidence_level=0.95, method="exact")  # Clopper–Pearson
        return counts, TestResult(
            "preference",
            "binomial",
            a,
            b,
            n,
            statistic=float(r.statistic),
            p=float(r.pvalue),
            dropped=missing,
            effect=float(r.statistic),
            ci_low=float(ci.low),
            ci_high=float(ci.high),
            effect_name=f"proportion preferring {a}",
        )
    r = stats.chisquare([counts[c] for c in conditions])
    chi2, k = float(r.statistic), len(conditions) - 1
    w_low, w_high = cohens_w_confidence(chi2, k, n)
    return counts, TestResult(
        "preference",
        "chi-square",
        "|".join(conditions),
        "",
        n,
        statistic=chi2,
        df=float(k),
        p=_finite(r.pvalue),
        dropped=missing,
        effect=math.sqrt(chi2 / n),
        ci_low=w_low,
        ci_high=w_high,
        effect_name="w",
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
    "cohens_w_confidence",
    "compare",
    "d_confidence",
    "describe",
    "dz_confidence",
    "ncp_interval",
    "paired_t",
    "preference_test",
    "rank_biserial",
    "rank_biserial_confidence",
    "stars",
    "two_sample_t",
    "wilcoxon",
]
