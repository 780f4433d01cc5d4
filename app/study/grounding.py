"""Grounding (SPEC §5 step 4): theta* from a participant's practice, or the protocol's theta_pop.

`theta* = argmax log L(theta)` on the participant's practice trials with `G(robot)` the trust
they reported for it after practice (0–10 ÷ 10, the same in every practice trial), fitted with
the trust core's `app.trust.grounding.ground` (Newton–Raphson; a MAP fit around theta_pop when the
protocol sets `ridge_tau`). The fit is used only when it is trustworthy; otherwise the
protocol's population `theta_pop` is, and the reason is recorded:

- fewer practice commands (inquire + instruct) than `trust.min_commands`;
- the fit fails: no modelled events, trust not identifiable (equal reported trusts), separation,
  a singular Hessian, non-convergence, or any other model error;
- the fit is unreliable: a standard error above `trust.max_se`, or a non-finite value.

With ``trust.model: trust-dynamics`` (`ground_dynamics`) the participant's practice — its
relational events, the outcomes its view showed, with the idle drain the seconds its view showed
a robot idle (each practice game replayed: app.study.practice.with_idle_time), and the trust
reported after it — is fitted by
the model's marginal likelihood (app.trust.dynamics_fit.fit_dynamics) with the protocol's
population parameters (`trust.dynamics`) as the prior centres: the parameters of
`trust.dynamics_free` (by default the two baselines and the trust coefficient) are fitted, each
shrunk toward its population value, the others keep theirs. A coefficient the practice does not
identify (its posterior sd above half its prior sd) keeps its population value, and the fit's
JSON says so (`identified`, `source`, `not_identified` with the reason); with none identified,
too few commands or a failed fit the population values are used and the reason recorded.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from app.constants import ROBOTS
from app.study.protocol import TrustModelSettings
from app.trust.design import TrialLog
from app.trust.events import count_commands
from app.trust.grounding import FIT, THETA_POP
from app.trust.grounding import ground as trust_ground
from app.trust.registry import DYNAMICS
from app.trust.statistics import STATISTIC_NAMES


@dataclass(frozen=True)
class GroundingResult:
    """The theta the participant's filter uses, where it came from and why."""

    theta: dict[str, float]
    source: str  # "fit" or "theta_pop"
    reason: str  # why theta_pop, or how the fit went
    fit: dict[str, object] | None = None  # the fit's JSON (theta, se, loglik, ...) when it ran
    n_commands: int = 0
    reported: dict[str, float] = field(default_factory=dict)
    #: trust-dynamics: the parameters the participant's filter uses (None: the paper's model)
    dynamics: dict[str, object] | None = None

    def to_dict(self) -> dict[str, object]:
        out: dict[str, object] = {
            "theta": dict(self.theta),
            "source": self.source,
            "reason": self.reason,
            "fit": self.fit,
            "n_commands": self.n_commands,
            "reported": dict(self.reported),
        }
        if self.dynamics is not None:
            out["model"] = DYNAMICS
            out["dynamics"] = dict(self.dynamics)
        return out


def ground(
    trials: Sequence[TrialLog],
    reported: Mapping[str, float],
    settings: TrustModelSettings,
    *,
    robots: Sequence[str] = ROBOTS,
    per_trial: Mapping[str, Mapping[str, float]] | None = None,
) -> GroundingResult:
    """Fit theta* to the practice `trials` with the `reported` trust (in [0, 1]) per robot.

    With `per_trial` (trial id -> robot -> trust, the practice trust probe) each trial is fitted
    with the trust reported after it; trials without a probe use `reported`.
    """
    reported = {r: float(reported[r]) for r in robots}
    if settings.trust_model == DYNAMICS:
        return ground_dynamics(trials, reported, settings, robots=robots, per_trial=per_trial)
    model = settings.model()
    pop = model.expand(settings.theta_pop)  # the paper's theta_pop as the model's
    n_commands = count_commands(e for t in trials for e in t.events)

    def fallback(reason: str, fit: dict[str, object] | None = None) -> GroundingResult:
        return GroundingResult(pop, THETA_POP, reason, fit, n_commands, reported)

    if not trials:
        return fallback("no practice trial to fit")
    if n_commands < settings.min_commands:
        return fallback(
            f"only {n_commands} practice commands (fewer than {settings.min_commands}): not fitted"
        )
    trust: Mapping[str, Mapping[str, float]] | Mapping[str, float] = reported
    if per_trial:
        trust = {
            t.trial: {r: float(per_trial.get(t.trial, reported)[r]) for r in robots} for t in trials
        }
    done = trust_ground(
        trials,
        trust,
        pop,
        robots=robots,
        memory=settings.memory,
        tau=settings.ridge_tau,
        model=model,
    )
    result = done.fit
    if done.source != FIT or result is None:
        return fallback(
            f"fit failed: {done.reason}", result.to_dict() if result is not None else None
        )
    info = result.to_dict()
    values = [*result.theta, *result.se]
    if not all(math.isfinite(float(v)) for v in values):
        return fallback("fit unreliable: a non-finite estimate or standard error", info)
    worst = int(np.argmax(result.se))
    if float(result.se[worst]) > settings.max_se:
        return fallback(
            f"fit unreliable: the standard error of {result.names[worst]} is "
            f"{float(result.se[worst]):.3g} (above {settings.max_se:g})",
            info,
        )
    theta = {n: float(v) for n, v in zip(STATISTIC_NAMES, result.theta, strict=True)}
    kind = (
        f"MAP fit (ridge tau={settings.ridge_tau:g})"
        if settings.ridge_tau
        else "maximum likelihood"
    )
    return GroundingResult(
        theta,
        FIT,
        f"{kind} on {n_commands} practice commands in {len(trials)} trials, "
        f"converged in {result.iterations} iterations",
        info,
        n_commands,
        reported,
    )


def ground_dynamics(
    trials: Sequence[TrialLog],
    reported: Mapping[str, float],
    settings: TrustModelSettings,
    *,
    robots: Sequence[str] = ROBOTS,
    per_trial: Mapping[str, Mapping[str, float]] | None = None,
) -> GroundingResult:
    """The trust-dynamics grounding (see the module docstring)."""
    from app.trust.dynamics_fit import (
        PersonData,
        fit_dynamics,
        free_parameters,
        has_exposures,
        kinds_seen,
    )

    reported = {r: float(reported[r]) for r in robots}
    pop = settings.dynamics_population()
    n_commands = count_commands(e for t in trials for e in t.events)

    def fallback(reason: str, fit: dict[str, object] | None = None) -> GroundingResult:
        return GroundingResult(
            dict(pop.theta), THETA_POP, reason, fit, n_commands, reported, pop.to_dict()
        )

    if not trials:
        return fallback("no practice trial to fit")
    if n_commands < settings.min_commands:
        return fallback(
            f"only {n_commands} practice commands (fewer than {settings.min_commands}): not fitted"
        )
    # the report after each practice trial: its probe, and the survey after the last
    reports: list[Mapping[str, float] | None] = [
        dict(per_trial[t.trial]) if per_trial and t.trial in per_trial else None for t in trials
    ]
    if reports[-1] is None:
        reports[-1] = reported
    person = PersonData("participant", list(trials), reports)
    free = {f.name for f in free_parameters(pop, kinds_seen([person]), has_exposures([person]))}
    names = [n for n in settings.dynamics_free if n in free]
    if not names:
        return fallback(f"none of {list(settings.dynamics_free)} can be fitted to this practice")
    try:
        result = fit_dynamics(
            [person],
            robots,
            population=pop,
            window=settings.window,
            memory=settings.memory,
            free_names=names,
        )
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        return fallback(f"fit failed: {type(exc).__name__}: {exc}")
    info = result.to_dict()
    fitted = [n for n in names if result.identified.get(n)]
    held = [f"{n} ({result.reason[n]})" for n in names if not result.identified.get(n)]
    if not fitted:
        return fallback(
            "fit did not identify any coefficient; population values used: " + "; ".join(held),
            info,
        )
    if not all(math.isfinite(float(result.estimate[n])) for n in fitted):
        return fallback("fit unreliable: a non-finite estimate", info)
    reason = (
        f"marginal-likelihood MAP fit on {n_commands} practice commands in {len(trials)} "
        f"trials, shrunk toward the population values; fitted: {', '.join(fitted)}"
    )
    if held:
        reason += "; not identified, population value used: " + "; ".join(held)
    if not result.converged:
        reason += " (the optimiser stopped before its tolerance)"
    return GroundingResult(
        dict(result.params.theta),
        FIT,
        reason,
        info,
        n_commands,
        reported,
        result.params.to_dict(),
    )


__all__ = ["FIT", "THETA_POP", "GroundingResult", "ground", "ground_dynamics"]
