"""Trust level from a posterior over the trust grid (SPEC §3): mean, mean-variance, VaR, CVaR.

A specification string picks the measure: ``mean`` (the default), ``meanvar:BETA``
(mean − BETA·variance, clipped to [0, 1]), ``var:A`` (the lower A-quantile
``min{g : F(g) >= A}``) and ``cvar:A`` (the mean of the lowest probability mass A,
``(1/A)[sum_{g < v} g p(g) + v (A - F(v-))]`` with ``v`` = ``var:A``). ``A`` is in (0, 1].

Cumulative sums carry rounding error, so ``F(g) >= A`` is tested as ``F(g) >= A - 1e-12``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The trust grid g = 0, 0.1, ..., 1.0 (exact decimal values k/10).
GRID: np.ndarray = np.arange(11) / 10.0
#: Slack on F(g) >= a against rounding in the cumulative sum.
CDF_SLACK = 1e-12

KINDS = ("mean", "meanvar", "var", "cvar")


@dataclass(frozen=True, slots=True)
class RiskMeasure:
    """A parsed trust-level measure: `kind` in KINDS and its parameter (beta or a)."""

    kind: str = "mean"
    parameter: float | None = None

    def __str__(self) -> str:
        return self.kind if self.parameter is None else f"{self.kind}:{self.parameter:g}"

    def __call__(self, p: np.ndarray, grid: np.ndarray = GRID) -> float:
        return trust_level(p, self, grid)


def parse_risk(spec: str | RiskMeasure) -> RiskMeasure:
    """Parse ``mean``, ``meanvar:beta``, ``var:a`` or ``cvar:a``; raise ValueError otherwise."""
    if isinstance(spec, RiskMeasure):
        return spec
    text = spec.strip().lower()
    kind, sep, value = text.partition(":")
    if kind == "mean" and not sep:
        return RiskMeasure("mean")
    if kind not in KINDS or kind == "mean" or not sep:
        raise ValueError(f"unknown risk measure {spec!r}: use mean, meanvar:BETA, var:A or cvar:A")
    try:
        x = float(value)
    except ValueError:
        raise ValueError(f"risk measure {spec!r}: {value!r} is not a number") from None
    if kind == "meanvar":
        if not (np.isfinite(x) and x >= 0):
            raise ValueError(f"risk measure {spec!r}: beta must be finite and >= 0")
    elif not (0 < x <= 1):
        raise ValueError(f"risk measure {spec!r}: a must be in (0, 1]")
    return RiskMeasure(kind, x)


def _check(p: np.ndarray, grid: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    if p.shape != grid.shape:
        raise ValueError(f"posterior has shape {p.shape}, grid has {grid.shape}")
    if not np.all(np.isfinite(p)) or np.any(p < 0) or abs(p.sum() - 1.0) > 1e-9:
        raise ValueError("posterior must be finite, non-negative and sum to 1")
    return p


def posterior_mean(p: np.ndarray, grid: np.ndarray = GRID) -> float:
    """E[G] under `p`."""
    return float(np.dot(grid, p))


def posterior_variance(p: np.ndarray, grid: np.ndarray = GRID) -> float:
    """Var[G] under `p` (computed about the mean, never negative)."""
    m = np.dot(grid, p)
    return float(np.dot((grid - m) ** 2, p))


def mean_variance(p: np.ndarray, beta: float, grid: np.ndarray = GRID) -> float:
    """mean − beta·variance, clipped to [0, 1]."""
    return float(np.clip(posterior_mean(p, grid) - beta * posterior_variance(p, grid), 0.0, 1.0))


def value_at_risk(p: np.ndarray, a: float, grid: np.ndarray = GRID) -> float:
    """min{g : F(g) >= a}."""
    cdf = np.cumsum(p)
    k = int(np.argmax(cdf >= a - CDF_SLACK)) if np.any(cdf >= a - CDF_SLACK) else len(grid) - 1
    return float(grid[k])


def conditional_value_at_risk(p: np.ndarray, a: float, grid: np.ndarray = GRID) -> float:
    """Mean of the lowest mass a: (1/a)[sum_{g<v} g p(g) + v (a − F(v⁻))], v = VaR_a."""
    cdf = np.cumsum(p)
    hit = cdf >= a - CDF_SLACK
    k = int(np.argmax(hit)) if np.any(hit) else len(grid) - 1
    v = grid[k]
    below = cdf[k - 1] if k > 0 else 0.0
    tail = float(np.dot(grid[:k], p[:k]))
    return float((tail + v * (a - below)) / a)


def trust_level(
    p: np.ndarray, measure: str | RiskMeasure = "mean", grid: np.ndarray = GRID
) -> float:
    """The trust level of posterior `p` over `grid` under `measure` (a spec string or RiskMeasure)."""
    m = parse_risk(measure)
    p = _check(p, grid)
    if m.kind == "mean":
        return posterior_mean(p, grid)
    assert m.parameter is not None
    if m.kind == "meanvar":
        return mean_variance(p, m.parameter, grid)
    if m.kind == "var":
        return value_at_risk(p, m.parameter, grid)
    return conditional_value_at_risk(p, m.parameter, grid)


__all__ = [
    "GRID",
    "RiskMeasure",
    "conditional_value_at_risk",
    "mean_variance",
    "parse_risk",
    "posterior_mean",
    "posterior_variance",
    "trust_level",
    "value_at_risk",
]
