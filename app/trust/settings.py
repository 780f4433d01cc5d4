"""How the online trust filter runs (SPEC §3): :class:`FilterSettings`, defined once.

A study protocol's ``trust`` block is these settings plus the grounding fit's
(``app.study.protocol.trust.TrustModelSettings`` derives from this class); the autonomy loop
builds its filter from them, and ``sartrust validate`` measures a configuration of them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from app.constants import ROBOTS
from app.trust.events import HUMAN
from app.trust.filter import DRIFT_SD, TrustFilter
from app.trust.model import ModelSpec
from app.trust.options import DriftModel, Effects, Prior
from app.trust.priors import PRIOR_SD, PROBE_SD
from app.trust.registry import PAPER, RECOMMENDED_ALIAS, resolve
from app.trust.risk import parse_risk


class FilterSettings(BaseModel):
    """The online filter: windows, memory, drift, prior, trust level and the model's extensions."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    trust_model: str = Field(
        PAPER,
        alias="model",
        description="the trust model (app.trust.registry): li-zhang-2024 (the paper), "
        "trust-dynamics, or recommended (the model of model_choice, named when loaded)",
    )
    model_choice: dict[str, Any] | None = Field(
        None,
        description="a pilot's choice of model (`sartrust fit --model recommended`: its JSON's "
        "model_choice, or the whole JSON): what `model: recommended` runs",
    )
    window: float = Field(10.0, gt=0, description="T: window length of the online filter, s")
    memory: float = Field(30.0, gt=0, description="W: memory window of the statistics, s")
    drift: float = Field(0.02, ge=0, le=1, description="eps: drift of the predict step")
    prior: Prior = Field(
        "reported", description="pi_0: uniform, or centred on the trust reported after practice"
    )
    prior_sd: float = Field(PRIOR_SD, gt=0, description="sd of the reported-trust prior")
    risk: str = Field("mean", description="trust level: mean | meanvar:beta | var:a | cvar:a")
    carry_over: bool = Field(
        True, description="the filter carries over between a condition's trials"
    )
    # model extensions (docs/model.md §9); the defaults are the paper's model, li-zhang-2024
    effects: Effects = Field(
        "shared", description="trust effects: one coefficient, or trust_inquire/trust_instruct"
    )
    statistics: tuple[str, ...] = Field(
        (), description="extra statistics of the model: recency, refusal"
    )
    drift_model: DriftModel = Field(
        "uniform", description="predict step: the paper's, or slow Gaussian drift + sudden change"
    )
    drift_sd: float = Field(DRIFT_SD, gt=0, description="sd of the slow drift per window (mixture)")
    probe_observation: bool = Field(
        False, description="the main-phase trust probe re-anchors the carried-over posterior"
    )
    probe_sd: float = Field(PROBE_SD, gt=0, description="sd of a probe answer around trust")

    @model_validator(mode="before")
    @classmethod
    def _recommended(cls, data: Any) -> Any:
        """``model: recommended`` becomes the model of ``model_choice`` (app.trust.selection)."""
        if not isinstance(data, Mapping):
            return data
        data = dict(data)
        choice = data.get("model_choice")
        if isinstance(choice, Mapping) and isinstance(choice.get("model_choice"), Mapping):
            choice = data["model_choice"] = dict(choice["model_choice"])  # a fit's whole JSON
        key = "model" if "model" in data else "trust_model"
        if data.get(key) == RECOMMENDED_ALIAS:
            name = choice.get("model") if isinstance(choice, Mapping) else None
            data[key] = resolve(RECOMMENDED_ALIAS, None if name is None else str(name))
        return data

    @field_validator("statistics")
    @classmethod
    def _statistics(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        return ModelSpec("shared", tuple(value)).statistics  # known names, canonical order

    @field_validator("trust_model")
    @classmethod
    def _trust_model(cls, value: str) -> str:
        return resolve(value)  # a known name ("recommended" was replaced by its choice)

    @field_validator("risk")
    @classmethod
    def _risk(cls, value: str) -> str:
        return str(parse_risk(value))

    def model(self) -> ModelSpec:
        """The relational event model these settings name (app.trust.model)."""
        return ModelSpec(self.effects, self.statistics)

    def make_filter(
        self,
        theta: Mapping[str, float],
        robots: Sequence[str] = ROBOTS,
        *,
        carry_over: bool | None = None,
        human: str = HUMAN,
    ) -> TrustFilter:
        """A filter with these settings (``carry_over`` overrides the settings' own)."""
        return TrustFilter(
            dict(theta),
            robots,
            human=human,
            memory=self.memory,
            drift=self.drift,
            prior=self.prior,
            risk=self.risk,
            carry_over=self.carry_over if carry_over is None else carry_over,
            prior_sd=self.prior_sd,
            model=self.model(),
            drift_model=self.drift_model,
            drift_sd=self.drift_sd,
            probe_sd=self.probe_sd,
        )


__all__ = ["FilterSettings"]
