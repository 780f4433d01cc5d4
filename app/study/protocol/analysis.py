"""The analysis plan (declared before data collection): the primary outcomes and their tests,
the multiplicity correction and the pre-registration's free texts.

``sartrust analyze`` marks the plan's primary tests confirmatory and every other result
exploratory, and corrects the p-values within each family with the plan's method;
``sartrust protocol plan FILE`` writes the pre-registration document from it (docs/data.md).
"""

from __future__ import annotations

from typing import Literal, get_args

from pydantic import Field, model_validator

from app.study.protocol.base import _Model

#: per-participant measures of the main phase (fluency and NASA-TLX items are added by id:
#: the fluency item's id, ``tlx_<id>`` for a TLX item)
OBJECTIVE_MEASURES = ("success_rate", "duration", "commands", "commands_per_minute")
#: tests a plan may name; ``gee`` models the per-game outcome (objective measures only),
#: ``wilcoxon`` is for questionnaire items, ``binomial`` for the preference
TESTS = ("gee", "paired_t", "two_sample_t", "wilcoxon", "binomial")
#: the multiplicity corrections (``statsmodels.stats.multitest.multipletests`` methods)
Correction = Literal[
    "holm",
    "bonferroni",
    "sidak",
    "holm-sidak",
    "simes-hochberg",
    "hommel",
    "fdr_bh",
    "fdr_by",
    "none",
]
CORRECTIONS: tuple[str, ...] = get_args(Correction)


class PrimaryTest(_Model):
    """One confirmatory test: a measure and the test of the condition effect on it."""

    measure: str = Field(min_length=1)
    test: Literal["gee", "paired_t", "two_sample_t", "wilcoxon", "binomial"]
    hypothesis: str = ""  # the prediction in words, for the pre-registration

    @model_validator(mode="after")
    def _fits(self) -> PrimaryTest:
        if self.test == "gee" and self.measure not in OBJECTIVE_MEASURES:
            raise ValueError(
                f"test gee models a per-game outcome: measure must be one of "
                f"{', '.join(OBJECTIVE_MEASURES)}, not {self.measure!r}"
            )
        if self.test == "binomial" and self.measure != "preference":
            raise ValueError(f"test binomial is for the measure preference, not {self.measure!r}")
        if self.measure == "preference" and self.test != "binomial":
            raise ValueError(f"the measure preference is tested with binomial, not {self.test}")
        if self.test == "wilcoxon" and self.measure in OBJECTIVE_MEASURES:
            raise ValueError(
                f"test wilcoxon is for questionnaire items, not the objective {self.measure!r}"
            )
        return self


_PRIMARY = (
    PrimaryTest(
        measure="success_rate",
        test="gee",
        hypothesis="Teams succeed in more games with trust-preserved than with baseline "
        "shared autonomy.",
    ),
    PrimaryTest(
        measure="duration",
        test="paired_t",
        hypothesis="Successful games are shorter with trust-preserved shared autonomy.",
    ),
    PrimaryTest(
        measure="commands_per_minute",
        test="paired_t",
        hypothesis="Participants send fewer commands per minute with trust-preserved shared "
        "autonomy.",
    ),
)


class AnalysisPlan(_Model):
    """What the study will test, declared before any data (SPEC §5's tests by default)."""

    primary: tuple[PrimaryTest, ...] = _PRIMARY
    correction: Correction = "holm"
    alpha: float = Field(0.05, gt=0, lt=1)
    sample_size: int | None = Field(None, ge=2)  # planned completers (null: not declared)
    sample_size_rationale: str = ""
    stopping_rule: str = ""
    exploratory: str = (
        "Every other test in the report (the other objective measures, the questionnaire "
        "items, the preference, period, game and order effects) is exploratory."
    )

    @model_validator(mode="after")
    def _unique(self) -> AnalysisPlan:
        seen = [(p.measure, p.test) for p in self.primary]
        if len(set(seen)) != len(seen):
            raise ValueError(f"a primary test is named twice: {seen}")
        return self


__all__ = ["CORRECTIONS", "OBJECTIVE_MEASURES", "TESTS", "AnalysisPlan", "PrimaryTest"]
