"""Confirmatory and exploratory results, and the multiplicity correction within each family.

The plan's primary tests (the protocol's ``analysis.primary``: a measure and a test, the
condition effect) form the *confirmatory* family. Every other result is exploratory, in a
family of its own kind:

- ``objective``: the paired t and the GEE condition effect of the objective measures;
- ``questionnaire``: paired t and Wilcoxon of the fluency and NASA-TLX items;
- ``preference``: the binomial (or chi-square) test;
- ``design effects``: the GEE's period, game and order terms;
- ``replication``: the paper's two-sample t-tests, which treat the two conditions' values as
  independent samples — the design is within-subject, so they are reported as the paper's
  replication only (role ``replication``), corrected within their own family.

Within each family the p-values are adjusted with the plan's method
(``statsmodels.stats.multitest.multipletests``: Holm by default); a result without a p-value
keeps none and does not count toward its family's size.
"""

from __future__ import annotations

import dataclasses
import gc
from collections.abc import Sequence

from app.analysis.models import OUTCOMES
from app.analysis.stats import TestResult

TEST_IDS = {
    "gee": "GEE",
    "paired_t": "paired t",
    "two_sample_t": "two-sample t",
    "wilcoxon": "wilcoxon",
    "binomial": "binomial",
}
FAMILIES = ("confirmatory", "objective", "questionnaire", "preference", "design effects",
            "replication")  # fmt: skip


def family_of(t: TestResult, primary: set[tuple[str, str]]) -> tuple[str, str]:
    """(family, role) of a result."""
    condition_effect = t.term in ("", "condition")
    if condition_effect and (t.measure, t.test) in primary:
        return "confirmatory", "confirmatory"
    if t.test in ("binomial", "chi-square") and ("preference", "binomial") in primary:
        return "confirmatory", "confirmatory"
    if t.test == "two-sample t":
        return "replication", "replication"
    if not condition_effect:
        return "design effects", "exploratory"
    if t.measure == "preference":
        return "preference", "exploratory"
    if t.measure in OUTCOMES:
        return "objective", "exploratory"
    return "questionnaire", "exploratory"


def adjust(
    tests: Sequence[TestResult],
    primary: Sequence[tuple[str, str]],
    *,
    method: str = "holm",
    alpha: float = 0.05,
) -> list[TestResult]:
    """The results with family, role, adjusted p and decision; `primary` as (measure, test id)."""
    from statsmodels.stats.multitest import multipletests

    wanted = {(m, TEST_IDS[t]) for m, t in primary}
    labelled = []
    for t in tests:
        family, role = family_of(t, wanted)
        labelled.append(dataclasses.replace(t, family=family, role=role))
    out = list(labelled)
    for family in FAMILIES:
        idx = [i for i, t in enumerate(labelled) if t.family == family and t.p is not None]
        if not idx:
            continue
        pvals = [labelled[i].p for i in idx]
        if method == "none":
            adjusted = [float(p) for p in pvals]  # type: ignore[arg-type]  # idx: tests with a p only
            rejected = [a < alpha for a in adjusted]
        else:
            # multipletests' Holm branch calls gc.collect(), which walks the whole heap (a
            # second with matplotlib and pandas loaded): frozen objects are not walked (a heap
            # frozen already, by the report's drawing, stays frozen)
            outer = gc.get_freeze_count() > 0
            gc.freeze()
            try:
                rej, adj, _, _ = multipletests(pvals, alpha=alpha, method=method)
            finally:
                if not outer:
                    gc.unfreeze()
            adjusted, rejected = [float(a) for a in adj], [bool(r) for r in rej]
        for i, a, r in zip(idx, adjusted, rejected, strict=True):
            out[i] = dataclasses.replace(labelled[i], p_adjusted=a, correction=method, reject=r)
    return out


__all__ = ["FAMILIES", "TEST_IDS", "adjust", "family_of"]
