"""Which relational event model: the paper's (``li-zhang-2024``, the default) or an extension.

A ``ModelSpec`` names the statistics of the model and so the coefficients of theta:

- ``effects``: ``shared`` (the paper: one ``trust`` coefficient on both of a robot's dyads) or
  ``type_specific`` (``trust_inquire`` on the inquire dyad, ``trust_instruct`` on the instruct
  dyad, so that the mix of commands carries trust information);
- ``statistics``: extra endogenous statistics from app.trust.statistics.EXTRA_STATISTICS
  (``recency``, ``refusal``), kept by the same StatisticsTracker.

theta's names are the endogenous statistics (the paper's five, then the extras in canonical
order), then the trust coefficient(s). The default spec's names are exactly STATISTIC_NAMES.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from app.trust.options import EFFECTS
from app.trust.statistics import EXTRA_STATISTICS, STATISTIC_NAMES, TRUST_COLUMN

BASE_ENDOGENOUS = STATISTIC_NAMES[:TRUST_COLUMN]
TYPED_TRUST = ("trust_inquire", "trust_instruct")
DEFAULT_MODEL_NAME = "li-zhang-2024"


@dataclass(frozen=True)
class ModelSpec:
    effects: str = "shared"
    statistics: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.effects not in EFFECTS:
            raise ValueError(f"trust effects must be one of {EFFECTS}, got {self.effects!r}")
        unknown = [x for x in self.statistics if x not in EXTRA_STATISTICS]
        if unknown:
            raise ValueError(
                f"unknown statistic(s) {', '.join(unknown)}; known: {', '.join(EXTRA_STATISTICS)}"
            )
        canonical = tuple(x for x in EXTRA_STATISTICS if x in self.statistics)
        object.__setattr__(self, "statistics", canonical)

    @classmethod
    def parse(
        cls, effects: str = "shared", statistics: str | Sequence[str] | None = None
    ) -> ModelSpec:
        """From CLI/protocol values: `statistics` as "recency,refusal" or a list."""
        if isinstance(statistics, str):
            items = tuple(x.strip() for x in statistics.split(",") if x.strip())
        else:
            items = tuple(statistics or ())
        return cls(effects, items)

    @property
    def typed(self) -> bool:
        return self.effects == "type_specific"

    @property
    def is_default(self) -> bool:
        return not self.typed and not self.statistics

    @property
    def endogenous(self) -> tuple[str, ...]:
        return BASE_ENDOGENOUS + self.statistics

    @property
    def trust_names(self) -> tuple[str, ...]:
        return TYPED_TRUST if self.typed else ("trust",)

    @property
    def names(self) -> tuple[str, ...]:
        return self.endogenous + self.trust_names

    def describe(self) -> str:
        if self.is_default:
            return DEFAULT_MODEL_NAME
        parts = ["type-specific trust"] if self.typed else []
        parts += list(self.statistics)
        return DEFAULT_MODEL_NAME + " + " + " + ".join(parts)

    def expand(self, theta: Mapping[str, float]) -> dict[str, float]:
        """The paper's theta (its six names) as this model's: its single ``trust`` on both
        type-specific coefficients, the extra statistics at 0 (the paper's model exactly).
        Any other mapping is returned as given."""
        theta = dict(theta)
        if set(theta) != set(STATISTIC_NAMES) or self.is_default:
            return theta
        for name in self.statistics:
            theta[name] = 0.0
        if self.typed:
            value = theta.pop("trust")
            theta.update({n: value for n in TYPED_TRUST})
        return {n: float(theta[n]) for n in self.names}

    def theta_vector(self, theta: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
        """theta as a vector in ``names`` order, from a mapping by name or a sequence.

        A mapping with the paper's six names is expanded first (``expand``).
        """
        names = self.names
        if isinstance(theta, Mapping):
            theta = self.expand(theta)
            missing = [n for n in names if n not in theta]
            extra = [n for n in theta if n not in names]
            if missing or extra:
                raise ValueError(f"theta: missing {missing}, unknown {extra}")
            vec = np.array([float(theta[n]) for n in names])
        else:
            vec = np.asarray(theta, dtype=float).reshape(-1)
            if vec.shape != (len(names),):
                raise ValueError(f"theta must have {len(names)} values, got {vec.shape}")
        if not np.all(np.isfinite(vec)):
            raise ValueError("theta must be finite")
        return vec


DEFAULT_MODEL = ModelSpec()


def spec_of_theta(theta: Mapping[str, float]) -> ModelSpec:
    """The model whose coefficients a theta mapping names (e.g. a fit's JSON)."""
    effects = "type_specific" if any(n in theta for n in TYPED_TRUST) else "shared"
    return ModelSpec(effects, tuple(n for n in EXTRA_STATISTICS if n in theta))


def spec_of_names(names: Sequence[str]) -> ModelSpec:
    """The model whose theta has exactly these names (in order); ValueError otherwise."""
    spec = spec_of_theta(dict.fromkeys(names, 0.0))
    if spec.names != tuple(names):
        raise ValueError(f"no model has the coefficients {list(names)}")
    return spec


__all__ = [
    "BASE_ENDOGENOUS",
    "DEFAULT_MODEL",
    "DEFAULT_MODEL_NAME",
    "EFFECTS",
    "TYPED_TRUST",
    "ModelSpec",
    "spec_of_names",
    "spec_of_theta",
]
