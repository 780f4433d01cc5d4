"""SPEC §3 settings: the online trust filter and the grounding fit."""

from __future__ import annotations

from pydantic import Field, field_validator

from app.trust.registry import PAPER
from app.trust.settings import FilterSettings
from app.trust.statistics import STATISTIC_NAMES

#: The default population theta (see study_protocols/li-zhang-2024.yaml for its provenance).
THETA_POP: dict[str, float] = {
    "baseline_inquire": -4.52,
    "baseline_instruct": -3.241,
    "inertia": -0.038,
    "reciprocity": -0.118,
    "command": 0.063,
    "trust": -0.326,
}
THETA_POP_SOURCE = (
    "sartrust fit (maximum likelihood) on the practice of 20 synthetic participants "
    "(app.participants, default settings: 30 practice trials, 319 commands), robots at 0.9/0.1, "
    "with the trust each reported on the survey after practice: python -m app.study.theta_pop "
    "--participants 20 --seed 1 (values rounded to 3 decimals)"
)


class TrustModelSettings(FilterSettings):
    """The online filter (:class:`app.trust.settings.FilterSettings`) and the grounding fit."""

    theta_pop: dict[str, float] = Field(
        default_factory=lambda: dict(THETA_POP),
        description="population theta: the grounding fallback (and the ridge prior's centre)",
    )
    theta_pop_source: str = Field(
        THETA_POP_SOURCE, description="how theta_pop was obtained (free text)"
    )
    ridge_tau: float | None = Field(
        1.0,
        gt=0,
        description="precision of a Gaussian prior on theta around theta_pop (MAP); null: ML",
    )
    max_se: float = Field(
        5.0, gt=0, description="a fit whose largest standard error exceeds this is unreliable"
    )
    min_commands: int = Field(
        5, ge=0, description="fewer practice commands than this: do not fit, use theta_pop"
    )

    def filter_settings(self) -> FilterSettings:
        """The filter's part of these settings alone."""
        return FilterSettings.model_validate(
            self.model_dump(include=set(FilterSettings.model_fields))
        )

    @field_validator("trust_model")
    @classmethod
    def _live_model(cls, value: str) -> str:
        if value != PAPER:  # the live server runs the paper's filter (docs/model.md §10)
            raise ValueError(
                f"model {value!r}: a study runs li-zhang-2024 live; the {value} model is for "
                "analysis (sartrust fit/infer/validate --model) — running it live is planned"
            )
        return value

    @field_validator("theta_pop")
    @classmethod
    def _theta(cls, value: dict[str, float]) -> dict[str, float]:
        missing = [n for n in STATISTIC_NAMES if n not in value]
        extra = [n for n in value if n not in STATISTIC_NAMES]
        if missing or extra:
            raise ValueError(
                f"theta_pop needs exactly the statistics {list(STATISTIC_NAMES)}"
                + (f"; missing {missing}" if missing else "")
                + (f"; unknown {extra}" if extra else "")
            )
        return {n: float(value[n]) for n in STATISTIC_NAMES}


__all__ = ["THETA_POP", "THETA_POP_SOURCE", "TrustModelSettings"]
