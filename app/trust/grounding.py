"""Fitting theta from whole trials, and the study's grounding with its documented fallback.

``fit_trials`` is ``build_design`` + ``fit_brem`` on TrialLogs. ``ground`` is what the study's
grounding step (SPEC §5, step 4) calls: it fits theta* on the practice trials with the reported
trust and falls back to the protocol's ``theta_pop`` when the fit is impossible (trust not
identifiable, separation, empty risk set, singular Hessian, non-convergence, overflow),
recording why.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from app.trust.design import TrialLog, build_design, risk_set
from app.trust.errors import TrustModelError
from app.trust.events import HUMAN
from app.trust.fit import FitResult, fit_brem, theta_vector
from app.trust.model import DEFAULT_MODEL, ModelSpec
from app.trust.statistics import STATISTIC_NAMES

Trust = Mapping[str, float] | Mapping[str, Mapping[str, float]]

#: where a participant's theta comes from: their own practice's fit, or the protocol's theta_pop
FIT = "fit"
THETA_POP = "theta_pop"
GROUNDING_SOURCES: tuple[str, ...] = (FIT, THETA_POP)


def _per_trial(trials: Sequence[TrialLog], trust: Trust) -> dict[str, dict[str, float]]:
    """Accept one trust per robot ({robot: G}) or per trial ({trial: {robot: G}})."""
    if all(isinstance(v, int | float) for v in trust.values()):
        flat = cast(Mapping[str, float], trust)  # the values are numbers: one G per robot
        return {t.trial: dict(flat) for t in trials}
    nested = cast(Mapping[str, Mapping[str, float]], trust)
    return {t.trial: dict(nested[t.trial]) for t in trials}


def fit_trials(
    trials: Sequence[TrialLog],
    trust: Trust,
    *,
    robots: Sequence[str] | None = None,
    human: str = HUMAN,
    memory: float = 30.0,
    theta_pop: Mapping[str, float] | Sequence[float] | None = None,
    tau: float | None = None,
    model: ModelSpec = DEFAULT_MODEL,
    **kwargs: Any,
) -> FitResult:
    """Fit theta to whole trials; `trust` is ``{robot: G}`` or ``{trial: {robot: G}}`` in [0, 1].

    Raises the errors of ``fit_brem`` (see app.trust.errors); other keyword arguments go to it.
    """
    per_trial = _per_trial(trials, trust)
    if robots is None:  # the robots given trust join those of the events (SPEC §2 risk set)
        robots = risk_set(trials, human, {r for g in per_trial.values() for r in g})
    design = build_design(trials, per_trial, robots=robots, human=human, memory=memory, model=model)
    return fit_brem(design, theta_pop=theta_pop, tau=tau, **kwargs)


@dataclass(frozen=True)
class Grounding:
    """theta for the main phase: from the fit (``source="fit"``) or ``theta_pop``, and why."""

    theta: dict[str, float]
    source: str
    reason: str
    fit: FitResult | None


def ground(
    trials: Sequence[TrialLog],
    trust: Trust,
    theta_pop: Mapping[str, float] | Sequence[float],
    *,
    robots: Sequence[str] | None = None,
    human: str = HUMAN,
    memory: float = 30.0,
    tau: float | None = None,
    model: ModelSpec = DEFAULT_MODEL,
) -> Grounding:
    """Fit theta* on practice trials, or fall back to `theta_pop` with the reason.

    With `tau` the fit is the MAP under the Gaussian prior centred on `theta_pop`. Never
    raises a TrustModelError: every failure becomes ``source="theta_pop"`` and its message.
    """
    if model.is_default:
        pop = dict(zip(STATISTIC_NAMES, map(float, theta_vector(theta_pop)), strict=True))
    else:  # the paper's theta_pop serves an extension (ModelSpec.expand)
        given = (
            dict(theta_pop)
            if isinstance(theta_pop, Mapping)
            else dict(zip(STATISTIC_NAMES, theta_pop, strict=True))
        )
        pop = dict(zip(model.names, map(float, model.theta_vector(given)), strict=True))
    try:
        result = fit_trials(
            trials,
            trust,
            robots=robots,
            human=human,
            memory=memory,
            theta_pop=pop if tau else None,
            tau=tau,
            model=model,
        )
    except (TrustModelError, ValueError) as exc:
        return Grounding(pop, "theta_pop", f"{type(exc).__name__}: {exc}", None)
    if not np.all(np.isfinite(result.theta)):  # defensive: fit_brem never returns NaN
        return Grounding(pop, "theta_pop", "non-finite estimate", result)
    return Grounding(result.params(), "fit", "converged", result)


__all__ = ["Grounding", "fit_trials", "ground"]
