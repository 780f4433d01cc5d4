"""SPEC §3 settings: the online trust filter and the grounding fit."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from app.study.protocol.base import _Model
from app.trust.model import ModelSpec
from app.trust.risk import parse_risk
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


class TrustModelSettings(_Model):
    """The online filter and the grounding fit."""

    window: float = Field(10.0, gt=0, description="T: window length of the online filter, s")
    memory: float = Field(30.0, gt=0, description="W: memory window of the statistics, s")
    drift: float = Field(0.02, ge=0, le=1, description="eps: drift of the predict step")
    prior: Literal["uniform", "reported"] = Field(
        "reported", description="pi_0: uniform, or centred on the trust reported after practice"
    )
    prior_sd: float = Field(0.15, gt=0, description="sd of the reported-trust prior")
    risk: str = Field("mean", description="trust level: mean | meanvar:beta | var:a | cvar:a")
    carry_over: bool = Field(
        True, description="the filter carries over between a condition's trials"
    )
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
    # model extensions (docs/model.md §9); the defaults are the paper's model, li-zhang-2024
    effects: Literal["shared", "type_specific"] = Field(
        "shared", description="trust effects: one coefficient, or trust_inquire/trust_instruct"
    )
    statistics: tuple[str, ...] = Field(
        (), description="extra statistics of the model: recency, refusal"
    )
    drift_model: Literal["uniform", "mixture"] = Field(
        "uniform", description="predict step: the paper's, or slow Gaussian drift + sudden change"
    )
    drift_sd: float = Field(0.05, gt=0, description="sd of the slow drift per window (mixture)")
    probe_observation: bool = Field(
        False, description="the main-phase trust probe re-anchors the carried-over posterior"
    )
    probe_sd: float = Field(0.15, gt=0, description="sd of a probe answer around trust")

    @field_validator("statistics")
    @classmethod
    def _statistics(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        return ModelSpec("shared", tuple(value)).statistics  # known names, canonical order

    def model(self) -> ModelSpec:
        """The relational event model these settings name (app.trust.model)."""
        return ModelSpec(self.effects, self.statistics)

    @field_validator("risk")
    @classmethod
    def _risk(cls, value: str) -> str:
        return str(parse_risk(value))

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
