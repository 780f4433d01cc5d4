"""SPEC §3 settings: the online trust filter and the grounding fit."""

from __future__ import annotations

from typing import Any

from pydantic import Field, field_validator, model_validator

from app.trust.registry import DYNAMICS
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


#: the parameters fitted to each participant's practice under trust-dynamics: the two
#: baselines and the trust coefficient (the population's gains, dynamics and person laws are
#: kept: one person's few practice games cannot tell them)
DYNAMICS_FREE: tuple[str, ...] = ("baseline_inquire", "baseline_instruct", "trust")


def _default_dynamics(theta_pop: dict[str, float] | None = None) -> Any:
    from app.trust.dynamics import DEFAULT_THETA, DynamicsParams

    theta = dict(DEFAULT_THETA)
    for name in ("baseline_inquire", "baseline_instruct", "inertia", "reciprocity", "command"):
        theta[name] = float((theta_pop or THETA_POP)[name])
    return DynamicsParams(theta=theta)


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

    dynamics: dict[str, Any] | None = Field(
        None,
        description="trust-dynamics: the population parameters (a pilot's `sartrust fit --model "
        "trust-dynamics` params); null: the model's documented defaults with theta_pop's timing "
        "coefficients and baselines",
    )
    dynamics_free: tuple[str, ...] = Field(
        DYNAMICS_FREE,
        description="trust-dynamics: the parameters fitted to each participant's practice (the "
        "others keep their population values)",
    )

    @field_validator("dynamics")
    @classmethod
    def _dynamics(cls, value: dict[str, Any] | None) -> dict[str, Any] | None:
        if value is None:
            return None
        from app.trust.dynamics import DynamicsParams

        if "params" in value and isinstance(value["params"], dict):  # a fit's whole JSON
            value = value["params"]
        try:
            return DynamicsParams.from_dict(value).to_dict()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"trust-dynamics parameters: {exc}") from None

    @field_validator("dynamics_free")
    @classmethod
    def _free(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        from app.trust.dynamics_fit import free_parameters
        from app.trust.outcomes import OUTCOME_KINDS

        known = [f.name for f in free_parameters(_default_dynamics(), OUTCOME_KINDS, idle=True)]
        unknown = [v for v in value if v not in known]
        if unknown:
            raise ValueError(f"dynamics_free: unknown {unknown}; known {known}")
        if not value:
            raise ValueError("dynamics_free: name at least one parameter")
        return tuple(value)

    @model_validator(mode="after")
    def _live_model(self) -> TrustModelSettings:
        if self.trust_model == DYNAMICS and self.risk != "mean":
            raise ValueError(
                f"risk {self.risk!r}: the trust-dynamics model runs live with the posterior "
                "mean as its trust level (risk: mean)"
            )
        return self

    def dynamics_population(self) -> Any:
        """The trust-dynamics population parameters (``DynamicsParams``): `dynamics`, or the
        defaults with theta_pop's baselines and timing coefficients (its trust coefficient,
        attenuated by a report standing for a whole game, is not the model's)."""
        if self.dynamics is not None:
            from app.trust.dynamics import DynamicsParams

            return DynamicsParams.from_dict(self.dynamics)
        return _default_dynamics(self.theta_pop)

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


__all__ = ["DYNAMICS_FREE", "THETA_POP", "THETA_POP_SOURCE", "TrustModelSettings"]
