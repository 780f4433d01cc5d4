"""Grounding the trust-dynamics model: the marginal likelihood over the latent trust, pooled.

A pilot (or one participant's practice) is a list of people, each with trials, the outcomes
their view showed and the reports they gave. The report is a noisy measurement of the latent
trust at the time it was given, not the trust of the whole trial, so the fit does not attenuate
``theta_trust`` the way a regression on the report does (docs/model.md §10).

- **Marginal likelihood.** ``log p(data | params)`` summed over people, the latent trust paths
  and each person's rate offset and baseline integrated out exactly on the model's grid (the
  filter's normalisers, app.trust.dynamics). The person-level latents are random effects with a
  population law (``rate_sd``, ``baseline_mean``, ``baseline_sd`` are fitted): each person's
  posterior is shrunk toward the population (``people`` in the result).
- **Population prior.** Every free parameter has a normal prior on its unconstrained scale
  (``PRIORS``: centre = the population value, a documented default or a population fit passed
  as `population`), so the fit is the MAP and stays finite when the data say little.
- **Standard errors** from the inverse of the Hessian of the negative log posterior (central
  finite differences) on the unconstrained scale, by the delta method on the natural scale.
- **Not identified.** A parameter whose posterior sd is more than ``IDENTIFIED_RATIO`` (0.5) of its
  prior sd — the data did not halve its uncertainty — or whose outcome kind never occurs, is
  *not identified*: its population value is used and the others are refitted with it fixed;
  ``identified[name]`` is False and ``source[name]`` is ``"population"``.

The endogenous coefficients (inertia, reciprocity, command) are taken from the paper's Poisson
fit on the same trials (they describe timing, not trust) and held fixed; the baselines, the
trust coefficient and the dynamics are fitted here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import minimize

from app.constants import ROBOTS
from app.trust.design import TrialLog, gap_between
from app.trust.dynamics import (
    DynamicsCore,
    DynamicsFilter,
    DynamicsMixture,
    DynamicsParams,
    Op,
    TapeBatch,
)
from app.trust.events import HUMAN
from app.trust.offline import window_bounds
from app.trust.outcomes import OUTCOME_KINDS, outcome_kind
from app.trust.statistics import STATISTIC_NAMES

IDENTIFIED_RATIO = 0.5
#: a fit restarts L-BFGS-B from where it stopped until a run raises the log posterior by less
#: than this, at most MAX_RUNS runs (_converge)
RESTART_TOL = 1e-3
MAX_RUNS = 20
#: the command weights a fit chooses between by cross-validation (choose_command_weight)
COMMAND_WEIGHTS = (0.3, 1.0)
GAIN_BOUND = 0.9
#: fit_laplace: the curvature (times the largest) that holds the law at the MAP in a direction
#: in which the likelihood curves the wrong way
HOLD = 1e8


@dataclass(frozen=True)
class PersonData:
    """One person's trials (in order), the reports given after each (None: none) and,
    optionally, a report given before the first trial and when it was given (`initial_at`, on
    the clock of the trials' ``started_at``/``ended_at``; None: not known)."""

    pid: str
    trials: Sequence[TrialLog]
    reports: Sequence[Mapping[str, float] | None]
    initial: Mapping[str, float] | None = None
    initial_at: float | None = None


def trial_gaps(trials: Sequence[TrialLog], initial_at: float | None = None) -> list[float]:
    """Per trial, the seconds of real time the filter relaxes before it (``start_trial``'s
    `gap`): from the previous trial's end, or for the first from `initial_at` (when the report
    read before it was given; None: nothing before it), by the trials' timestamps
    (app.trust.design.gap_between: 0 where a time is not known)."""
    out = []
    previous = initial_at
    for trial in trials:
        out.append(gap_between(previous, trial))
        previous = trial.ended_at
    return out


# -- the free parameters -----------------------------------------------------------------------
def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


@dataclass(frozen=True)
class Free:
    """A free parameter: its transform to the unconstrained scale and its prior there."""

    name: str
    kind: str  # identity | log | logit | gain
    centre: float  # natural scale: the population value
    prior_sd: float  # unconstrained scale

    def to_z(self, x: float) -> float:
        if self.kind == "log":
            return math.log(x)
        if self.kind == "logit":
            return _logit(min(max(x, 1e-6), 1 - 1e-6))
        if self.kind == "gain":
            return math.atanh(max(min(x / GAIN_BOUND, 1 - 1e-9), -1 + 1e-9))
        return x

    def from_z(self, z: float) -> float:
        if self.kind == "log":
            return math.exp(z)
        if self.kind == "logit":
            return 1.0 / (1.0 + math.exp(-z))
        if self.kind == "gain":
            return GAIN_BOUND * math.tanh(z)
        return z

    def derivative(self, z: float) -> float:
        """d natural / d z, for the delta method."""
        if self.kind == "log":
            return math.exp(z)
        if self.kind == "logit":
            p = self.from_z(z)
            return p * (1 - p)
        if self.kind == "gain":
            return GAIN_BOUND * (1 - math.tanh(z) ** 2)
        return 1.0


#: prior sd on the unconstrained scale for each fitted scalar parameter
SCALAR_PRIORS: dict[str, tuple[str, float]] = {
    "relax_time": ("log", 1.0),
    "diffusion": ("log", 1.0),
    "report_sd": ("log", 0.5),
    "rate_sd": ("log", 0.5),
    "baseline_mean": ("logit", 1.0),
    # trust at the start of a person's first game, from their set point: a population value
    # (one practice game per person shows where trust starts and where it relaxes to, by the
    # time course of its commands and the report at its end; a person's own offset would need
    # several first games), sd 0.25 on the trust scale around the population's (0: none)
    "initial_offset": ("identity", 0.25),
}
#: held at the population value, never fitted: a pilot of practice trials without sudden
#: changes cannot tell them (sudden change against diffusion; the spread of the start against
#: that of the baselines)
FIXED = ("change_rate", "initial_sd", "baseline_sd")
#: the burst factor's dispersion when the population has none (Poisson): a start well inside
#: over-dispersion, the prior wide enough (log scale sd 1.5) to reach near-Poisson data
DISPERSION_CENTRE = 3.0
DISPERSION_PRIOR_SD = 1.5
#: the experience scaling when the population has none (constant gains): κ 0.1, ρ 0.95
EXPERIENCE_CENTRE = 0.1
EXPERIENCE_PRIOR_SD = 1.5
EXPERIENCE_MEMORY_CENTRE = 0.95
EXPERIENCE_MEMORY_PRIOR_SD = 1.0
#: the idle drain (per s seen idle) when the population has none: 0.01 (a minute idle takes
#: 45 % of the trust), the prior wide on the log scale (sd 2: 0.0002 to 0.5 within 2 sd)
DRAIN_CENTRE = 0.01
DRAIN_PRIOR_SD = 2.0
#: the extensions' parameters: held at the population values (Poisson commands, constant gains)
#: they give the model without them
EXTENSIONS = ("dispersion", "experience", "experience_memory")
#: the parameters that enter only the command likelihood (not fitted when it has no weight)
COMMAND_ONLY = ("baseline_inquire", "baseline_instruct", "trust", "rate_sd", "dispersion")
BASELINE_PRIOR_SD = 2.0
TRUST_PRIOR_SD = 2.0
GAIN_PRIOR_SD = 1.0


def free_parameters(
    population: DynamicsParams, kinds: Sequence[str], idle: bool = False
) -> list[Free]:
    """The free parameters around `population`: baselines, trust, a gain per kind in `kinds`,
    the idle drain if the data show robots idle (`idle`), the dynamics and the person-level
    laws."""
    th = population.theta
    out = [
        Free("baseline_inquire", "identity", float(th["baseline_inquire"]), BASELINE_PRIOR_SD),
        Free("baseline_instruct", "identity", float(th["baseline_instruct"]), BASELINE_PRIOR_SD),
        Free("trust", "identity", float(th["trust"]), TRUST_PRIOR_SD),
    ]
    out += [Free(f"gain_{k}", "gain", population.gain(k), GAIN_PRIOR_SD) for k in kinds]
    if idle:
        d = float(population.drain)
        out.append(Free("drain", "log", d if d > 0 else DRAIN_CENTRE, DRAIN_PRIOR_SD))
    out += [
        Free(name, kind, float(getattr(population, name)), sd)
        for name, (kind, sd) in SCALAR_PRIORS.items()
    ]
    phi = population.dispersion
    out.append(
        Free("dispersion", "log", DISPERSION_CENTRE if phi is None else phi, DISPERSION_PRIOR_SD)
    )
    kappa, rho = population.experience, population.experience_memory
    out.append(
        Free("experience", "log", kappa if kappa > 0 else EXPERIENCE_CENTRE, EXPERIENCE_PRIOR_SD)
    )
    out.append(
        Free(
            "experience_memory",
            "logit",
            rho if rho < 1.0 else EXPERIENCE_MEMORY_CENTRE,
            EXPERIENCE_MEMORY_PRIOR_SD,
        )
    )
    return out


def params_from(
    population: DynamicsParams, free: Sequence[Free], values: Mapping[str, float]
) -> DynamicsParams:
    """`population` with the named natural-scale values put in."""
    theta = dict(population.theta)
    gains = {k: population.gain(k) for k in OUTCOME_KINDS}
    scalars: dict[str, float] = {}
    for f in free:
        x = float(values.get(f.name, f.centre))
        if f.name in STATISTIC_NAMES:
            theta[f.name] = x
        elif f.name.startswith("gain_"):
            gains[f.name[5:]] = x
        else:
            scalars[f.name] = x
    return population.replace(theta=theta, gains=gains, **scalars)


# -- the tapes ---------------------------------------------------------------------------------
def person_tape(
    params: DynamicsParams,
    person: PersonData,
    robots: Sequence[str] = ROBOTS,
    *,
    window: float = 10.0,
    memory: float = 30.0,
    human: str = HUMAN,
) -> list[Op]:
    """The filter's operations on one person's data (the endogenous statistics of `params`)."""
    filt = DynamicsFilter(params, robots, human=human, memory=memory, record=True)
    gaps = trial_gaps(person.trials, person.initial_at if person.initial else None)
    for k, trial in enumerate(person.trials):
        filt.start_trial(trial.trial, trial.start, person.initial if k == 0 else None, gaps[k])
        run_trial(filt, trial, window)
        report = person.reports[k] if k < len(person.reports) else None
        if report:
            filt.observe_report(report)
    assert filt.tape is not None
    return filt.tape


def run_trial(
    filt: DynamicsFilter | DynamicsMixture,
    trial: TrialLog,
    window: float,
    on_window: Callable[[float, list], None] | None = None,
) -> None:
    """Feed one trial's events, outcomes and exposures to `filt` in time order (at the same
    time an exposure, which closes the stretch before it, then a message, then an outcome),
    closing every window; `on_window(t_k, results)` after each."""
    events, outcomes, exposures = trial.events, trial.outcomes, trial.exposures
    i = j = x = 0
    for t_k in window_bounds(trial.start, trial.end, window):
        while True:
            tx = exposures[x].time if x < len(exposures) else math.inf
            te = events[i].time if i < len(events) else math.inf
            to = outcomes[j].time if j < len(outcomes) else math.inf
            if min(tx, te, to) > t_k:
                break
            if tx <= te and tx <= to:
                filt.add_exposure(exposures[x])
                x += 1
            elif te <= to:
                filt.add(events[i])
                i += 1
            else:
                filt.add_outcome(outcomes[j])
                j += 1
        results = filt.end_window(t_k)
        if on_window is not None:
            on_window(t_k, results)
    filt.end_trial(trial.end)


def has_exposures(people: Sequence[PersonData]) -> bool:
    """Whether any trial of the data shows a robot idle (else ``drain`` is not a parameter)."""
    return any(x.seconds > 0 for p in people for t in p.trials for x in t.exposures)


def kinds_seen(people: Sequence[PersonData], human: str = HUMAN) -> list[str]:
    """The outcome kinds that occur in the data, in OUTCOME_KINDS order."""
    seen: set[str] = set()
    for p in people:
        for t in p.trials:
            seen.update(o.kind for o in t.outcomes)
            for e in t.events:
                k = outcome_kind(e, human)
                if k is not None:
                    seen.add(k)
    return [k for k in OUTCOME_KINDS if k in seen]


# -- the result --------------------------------------------------------------------------------
@dataclass(frozen=True)
class DynamicsFit:
    """A fit of the trust-dynamics model (see the module docstring)."""

    params: DynamicsParams
    estimate: dict[
        str, float
    ]  # natural scale, every free parameter (population value if not identified)
    se: dict[str, float]  # NaN where not identified
    identified: dict[str, bool]
    source: dict[str, str]  # "fit" | "population" (app.trust.dynamics.PARAMETER_SOURCES)
    reason: dict[str, str]  # why a parameter is not identified ("" when it is)
    loglik: float  # marginal log likelihood at the estimate
    log_posterior: float
    converged: bool  # the last L-BFGS-B run of each optimisation moved it < RESTART_TOL
    evaluations: int  # of the log posterior, over every run (and the standard errors)
    n_people: int
    n_events: int
    people: dict[str, dict[str, float]] = field(default_factory=dict)
    runs: int = 1  # L-BFGS-B runs, each from where the previous stopped (_converge)

    @property
    def not_identified(self) -> list[str]:
        return [n for n, ok in self.identified.items() if not ok]

    def to_dict(self) -> dict[str, object]:
        return {
            "model": "trust-dynamics",
            "params": self.params.to_dict(),
            "estimate": self.estimate,
            "se": {k: (None if math.isnan(v) else v) for k, v in self.se.items()},
            "identified": self.identified,
            "source": self.source,
            "not_identified": {n: self.reason[n] for n in self.not_identified},
            "loglik": self.loglik,
            "log_posterior": self.log_posterior,
            "converged": self.converged,
            "evaluations": self.evaluations,
            "runs": self.runs,
            "people": self.n_people,
            "events": self.n_events,
            "person_estimates": self.people,
        }

    def summary(self) -> str:
        lines = [f"trust-dynamics fit: {self.n_people} people, {self.n_events} commands"]
        lines.append(f"{'parameter':<20} {'estimate':>10} {'se':>9}  source")
        for n, v in self.estimate.items():
            se = self.se[n]
            se_s = "—" if math.isnan(se) else f"{se:.3g}"
            src = self.source[n] if self.identified[n] else f"population ({self.reason[n]})"
            lines.append(f"{n:<20} {v:>10.4g} {se_s:>9}  {src}")
        return "\n".join(lines)


# -- the fit -----------------------------------------------------------------------------------
def _endogenous(
    people: Sequence[PersonData], robots: Sequence[str], memory: float, human: str
) -> dict[str, float]:
    """The paper's Poisson fit of the same trials with the reports as trust (for the timing
    coefficients and the start of the baselines), as a MAP with a normal prior of sd
    ``BASELINE_PRIOR_SD`` around the defaults; the defaults if it cannot be fitted."""
    from app.trust.errors import TrustModelError
    from app.trust.grounding import fit_trials

    trials, trust = [], {}
    for p in people:
        for k, t in enumerate(p.trials):
            rep = p.reports[k] if k < len(p.reports) else None
            rep = rep or p.initial
            if rep and all(r in rep for r in robots):
                trials.append(t)
                trust[t.trial] = {r: float(rep[r]) for r in robots}
    if trials:
        try:  # a MAP with the baselines' prior sd: a small pilot cannot give absurd timings
            return fit_trials(
                trials,
                trust,
                robots=robots,
                memory=memory,
                human=human,
                theta_pop=dict(DynamicsParams().theta),
                tau=1.0 / BASELINE_PRIOR_SD**2,
            ).params()
        except (TrustModelError, ValueError):
            pass
    return dict(DynamicsParams().theta)


def _population(
    people: Sequence[PersonData],
    robots: tuple[str, ...],
    population: DynamicsParams | None,
    memory: float,
    human: str,
    command_weight: float,
) -> DynamicsParams:
    """The prior centres of a fit: `population` at `command_weight`, or (None) the documented
    defaults with the endogenous coefficients and the baselines of the paper's fit."""
    if population is None:
        theta = _endogenous(people, robots, memory, human)
        start_theta = dict(DynamicsParams().theta)
        for n in ("baseline_inquire", "baseline_instruct", "inertia", "reciprocity", "command"):
            start_theta[n] = float(theta[n])
        return DynamicsParams(theta=start_theta, command_weight=command_weight)
    if command_weight != population.command_weight:
        return population.replace(command_weight=command_weight)
    return population


def fit_dynamics(
    people: Sequence[PersonData],
    robots: Sequence[str] = ROBOTS,
    *,
    population: DynamicsParams | None = None,
    window: float = 10.0,
    memory: float = 30.0,
    human: str = HUMAN,
    standard_errors: bool = True,
    max_iter: int = 200,
    free_names: Sequence[str] | None = None,
    command_weight: float = 1.0,
    run_iter: int | None = None,
) -> DynamicsFit:
    """The MAP fit of the trust-dynamics model to `people` (see the module docstring).

    `population` gives the prior centres (the population values): a pilot's fit when grounding
    one participant, else the documented defaults with the endogenous coefficients and the
    baselines from the paper's fit of the same data. `free_names` restricts the fitted
    parameters to those named (the others keep their population values). Each optimisation
    is L-BFGS-B restarted from where it stopped until it stops improving (``_converge``): at most
    `max_iter` iterations in all, `run_iter` in one run (None: no cap of its own).
    """
    if not people:
        raise ValueError("no people to fit")
    robots = tuple(robots)
    population = _population(people, robots, population, memory, human, command_weight)
    kinds = kinds_seen(people, human)
    free = free_parameters(population, kinds, has_exposures(people))
    if free_names is not None:
        unknown = sorted(set(free_names) - {f.name for f in free})
        if unknown:
            raise ValueError(f"not free parameters of these data: {unknown}")
        held = [f for f in free if f.name not in free_names]
        free = [f for f in free if f.name in free_names]
    if population.command_weight == 0.0:  # the commands carry no weight: nothing to tell these
        held = [
            *(held if free_names is not None else []),
            *(f for f in free if f.name in COMMAND_ONLY),
        ]
        free = [f for f in free if f.name not in COMMAND_ONLY]
        free_names = [f.name for f in free]
    tapes = [
        person_tape(population, p, robots, window=window, memory=memory, human=human)
        for p in people
    ]
    batch = TapeBatch(tapes, len(robots))
    n_events = sum(
        1
        for p in people
        for t in p.trials
        for e in t.events
        if e.sender == human and e.type in ("inquire", "instruct")
    )
    n_evals = [0]

    def objective_for(
        active: Sequence[Free], fixed: Mapping[str, float]
    ) -> Callable[[np.ndarray], float]:
        def objective(z: np.ndarray) -> float:
            n_evals[0] += 1
            values = dict(fixed)
            prior = 0.0
            for f, zi in zip(active, z, strict=True):
                values[f.name] = f.from_z(float(zi))
                prior += 0.5 * ((zi - f.to_z(f.centre)) / f.prior_sd) ** 2
            try:
                params = params_from(population, free, values)
                ll = batch.log_evidence(params)
            except (ValueError, FloatingPointError, OverflowError):
                return 1e12
            if not math.isfinite(ll):
                return 1e12
            return -ll + prior

        return objective

    fixed: dict[str, float] = {}
    reasons: dict[str, str] = {}
    for k in OUTCOME_KINDS:  # kinds that never occur keep their population value
        if k not in kinds:
            reasons[f"gain_{k}"] = "no such outcome in the data"
    active = list(free)
    z0 = np.array([f.to_z(f.centre) for f in active])
    result = _converge(objective_for(active, fixed), z0, max_iter, run_iter)
    z_hat = result.x
    converged = result.converged
    runs = result.runs
    se_z = np.full(len(active), math.nan)
    if standard_errors:
        se_z = _posterior_sd(objective_for(active, fixed), z_hat)
        weak = [
            f
            for f, s in zip(active, se_z, strict=True)
            if not math.isfinite(s) or s > IDENTIFIED_RATIO * f.prior_sd
        ]
        if weak:
            for f in weak:
                fixed[f.name] = f.centre
                reasons[f.name] = (
                    "the data did not halve its prior uncertainty"
                    if math.isfinite(se_z[active.index(f)])
                    else "flat likelihood"
                )
            keep = [i for i, f in enumerate(active) if f not in weak]
            active2 = [active[i] for i in keep]
            if active2:
                r2 = _converge(objective_for(active2, fixed), z_hat[keep], max_iter, run_iter)
                converged = converged and r2.converged
                runs += r2.runs
                se2 = _posterior_sd(objective_for(active2, fixed), r2.x)
                z_map = dict(zip([f.name for f in active2], r2.x, strict=True))
                se_map = dict(zip([f.name for f in active2], se2, strict=True))
                result = r2
            else:
                z_map, se_map = {}, {}
        else:
            z_map = dict(zip([f.name for f in active], z_hat, strict=True))
            se_map = dict(zip([f.name for f in active], se_z, strict=True))
    else:
        z_map = dict(zip([f.name for f in active], z_hat, strict=True))
        se_map = {}
    estimate, se, identified, source = {}, {}, {}, {}
    for f in free:
        if f.name in z_map:
            z = float(z_map[f.name])
            estimate[f.name] = f.from_z(z)
            s = se_map.get(f.name, math.nan)
            se[f.name] = abs(f.derivative(z)) * s if math.isfinite(s) else math.nan
            identified[f.name] = f.name not in reasons
            source[f.name] = "fit"
        else:
            estimate[f.name] = f.centre
            se[f.name] = math.nan
            identified[f.name] = False
            source[f.name] = "population"
    if free_names is not None:
        for f in held:
            estimate[f.name] = f.centre
            se[f.name] = math.nan
            identified[f.name] = False
            source[f.name] = "population"
            reasons[f.name] = (
                "the commands carry no weight (command_weight 0)"
                if population.command_weight == 0.0 and f.name in COMMAND_ONLY
                else "held at the population value (not fitted)"
            )
    for name in FIXED:
        estimate[name] = float(getattr(population, name))
        se[name] = math.nan
        identified[name] = False
        source[name] = "population"
        reasons[name] = "held at the population value (not fitted)"
    for name in reasons:
        if name not in estimate:  # a gain of a kind that never occurs: not a free parameter
            estimate[name] = population.gain(name[5:])
            se[name] = math.nan
            identified[name] = False
            source[name] = "population"
    params = params_from(population, free, {k: v for k, v in estimate.items() if k not in FIXED})
    ll = batch.log_evidence(params)
    people_est = {}
    for p, tape in zip(people, tapes, strict=True):
        core = DynamicsCore(params, len(robots))
        for op in tape:
            core.apply(op)
        people_est[p.pid] = core.person()
    return DynamicsFit(
        params=params,
        estimate=estimate,
        se=se,
        identified=identified,
        source=source,
        reason={n: reasons.get(n, "") for n in estimate},
        loglik=ll,
        log_posterior=-float(result.fun),
        converged=converged,
        evaluations=n_evals[0],
        runs=runs,
        n_people=len(people),
        n_events=n_events,
        people=people_est,
    )


def report_log_predictive(
    params: DynamicsParams,
    people: Sequence[PersonData],
    robots: Sequence[str] = ROBOTS,
    *,
    window: float = 10.0,
    memory: float = 30.0,
    human: str = HUMAN,
) -> np.ndarray:
    """Per person, ``log p(reports after the trials | everything else)`` under `params`: the
    evidence with the reports minus the evidence without them (the report before the first
    trial, if any, stays in both). This is what the reports say about a model's trust: the
    only measurement of trust a lab has."""
    robots = tuple(robots)

    def tape(p: PersonData) -> list[Op]:
        return person_tape(params, p, robots, window=window, memory=memory, human=human)

    with_reports = [tape(p) for p in people]
    without = [tape(PersonData(p.pid, p.trials, [None] * len(p.trials), p.initial)) for p in people]
    full = TapeBatch(with_reports, len(robots)).log_evidence(params, per_person=True)
    rest = TapeBatch(without, len(robots)).log_evidence(params, per_person=True)
    return np.asarray(full - rest)


@dataclass(frozen=True)
class WeightChoice:
    """The command weight chosen by cross-validation over a pilot's people."""

    weight: float
    scores: dict[float, float]  # weight -> summed held-out report log predictive
    folds: int
    fit: DynamicsFit  # the fit of all the people at the chosen weight
    #: weight -> the parameters fitted on each fold's training people (fold k tests the
    #: people ``i % folds == k``): what app.trust.selection scores on the held-out reports
    fold_params: dict[float, tuple[DynamicsParams, ...]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, object]:
        return {
            "command_weight": self.weight,
            "held_out_report_loglik": {str(k): v for k, v in self.scores.items()},
            "folds": self.folds,
        }


def choose_command_weight(
    people: Sequence[PersonData],
    robots: Sequence[str] = ROBOTS,
    *,
    weights: Sequence[float] = COMMAND_WEIGHTS,
    folds: int = 2,
    refit: bool = True,
    window: float = 10.0,
    memory: float = 30.0,
    human: str = HUMAN,
    max_iter: int = 200,
    free_names: Sequence[str] | None = None,
    full_fit: DynamicsFit | None = None,
    population: DynamicsParams | None = None,
    standard_errors: bool = False,
) -> WeightChoice:
    """How much the commands may move trust, chosen by how well the people's reports are
    predicted when they are held out. The people are split into `folds` folds (in order, every
    `folds`-th person); for each weight ``w`` (the tempering power of the command likelihood,
    ``command_weight``; 0 = trust from the outcomes and reports alone) the model is fitted on
    the other folds at that weight (`refit`) — or, without `refit`, fitted once per fold at
    weight 1 and filtered at weight ``w`` — and scored by ``report_log_predictive`` on the
    fold. The weight with the highest summed score wins (ties: the larger weight); the result
    is the fit of everyone at it (without `refit`: the fit at weight 1, filtered at it;
    `full_fit`, if given, is that fit at weight 1 and is not repeated), with its standard
    errors if `standard_errors` (and `refit`): then it is ``fit_dynamics`` of the people at
    that weight with these settings, made once."""
    if not people:
        raise ValueError("no people to fit")
    folds = max(2, min(int(folds), len(people)))

    def fit_at(group: Sequence[PersonData], w: float, errors: bool = False) -> DynamicsFit:
        return fit_dynamics(
            group,
            robots,
            population=population,
            standard_errors=errors,
            max_iter=max_iter,
            free_names=free_names,
            command_weight=w,
            window=window,
            memory=memory,
            human=human,
        )

    scores = {float(w): 0.0 for w in weights}
    fold_params: dict[float, list[DynamicsParams]] = {w: [] for w in scores}
    for k in range(folds):
        train = [p for i, p in enumerate(people) if i % folds != k]
        test = [p for i, p in enumerate(people) if i % folds == k]
        once = None if refit else fit_at(train, 1.0).params
        for w in scores:
            params = fit_at(train, w).params if once is None else once.replace(command_weight=w)
            fold_params[w].append(params)
            pred = report_log_predictive(
                params, test, robots, window=window, memory=memory, human=human
            )
            scores[w] += float(pred.sum())
    best = max(scores, key=lambda w: (scores[w], w))
    if refit and (best != 1.0 or standard_errors):
        fit = fit_at(people, best, standard_errors)
    else:
        fit = full_fit if full_fit is not None else fit_at(people, 1.0)
        if best != 1.0:
            fit = replace(fit, params=fit.params.replace(command_weight=best))
    return WeightChoice(best, scores, folds, fit, {w: tuple(ps) for w, ps in fold_params.items()})


@dataclass(frozen=True)
class ParameterLaplace:
    """The Laplace approximation of a fit's posterior over its fitted parameters: a normal
    law on their unconstrained scale (``Free.to_z``) centred on the MAP, its covariance the
    inverse Hessian of the negative log posterior there (app.trust.dynamics_fit.fit_laplace).
    The parameters not fitted keep the fit's values."""

    base: DynamicsParams  # the fit's parameters (the MAP)
    free: tuple[Free, ...]  # the fitted parameters, in the fit's order
    z: np.ndarray  # the MAP on the unconstrained scale
    cov: np.ndarray  # the covariance there
    log_posterior: float  # at the MAP (the fit's objective, with its priors)

    def params(self, z: Sequence[float] | np.ndarray) -> DynamicsParams:
        """The model's parameters at the unconstrained point `z`."""
        values = {f.name: f.from_z(float(zi)) for f, zi in zip(self.free, z, strict=True)}
        if "initial_offset" in values:  # an identity-scale draw far out: the model's bound
            values["initial_offset"] = min(max(values["initial_offset"], -1.0), 1.0)
        return params_from(self.base, self.free, values)

    def draws(self, n: int, seed: int = 0) -> list[DynamicsParams]:
        """`n` parameter points drawn from the normal law in antithetic pairs (``z ± L e``,
        L the covariance's Cholesky factor, e standard normal from `seed`; `n` odd: the MAP
        first); each stands for 1/n of the law."""
        if n < 1:
            raise ValueError(f"the number of parameter points must be >= 1, got {n}")
        if n == 1 or not len(self.z):
            return [self.base] * n
        chol = np.linalg.cholesky(self.cov)
        e = np.random.default_rng(seed).standard_normal((n // 2, len(self.z)))
        out = [self.base] if n % 2 else []
        for row in e:
            step = chol @ row
            out += [self.params(self.z + step), self.params(self.z - step)]
        return out


def fit_laplace(
    people: Sequence[PersonData],
    fit: DynamicsFit,
    robots: Sequence[str] = ROBOTS,
    *,
    population: DynamicsParams | None = None,
    window: float = 10.0,
    memory: float = 30.0,
    human: str = HUMAN,
) -> ParameterLaplace:
    """The Laplace approximation of `fit`'s posterior (a fit of `people` by ``fit_dynamics``
    with the same `population`, window and memory) over the parameters it fitted (``source``
    ``fit``): the central-difference Hessian of the same negative log posterior at the MAP,
    inverted, with the likelihood's part (the Hessian less the prior's precision) made
    positive semi-definite first: in a direction in which it curves the wrong way (a saddle,
    the grid's kinks) the law is held at the MAP (no spread), so it is nowhere wider than the
    prior. (Given the prior's spread there instead, the draws on ``hawkes`` 43 tracked at
    0.070-0.126 against the MAP's 0.056: docs/validity.md.)"""
    robots = tuple(robots)
    population = _population(people, robots, population, memory, human, fit.params.command_weight)
    free = free_parameters(population, kinds_seen(people, human), has_exposures(people))
    active = tuple(f for f in free if fit.source.get(f.name) == "fit")
    tapes = [
        person_tape(population, p, robots, window=window, memory=memory, human=human)
        for p in people
    ]
    batch = TapeBatch(tapes, len(robots))
    centre = np.array([f.to_z(f.centre) for f in active])
    sd = np.array([f.prior_sd for f in active])
    z_hat = np.array([f.to_z(fit.estimate[f.name]) for f in active])
    probe = ParameterLaplace(fit.params, active, z_hat, np.eye(len(active)), math.nan)

    def objective(z: np.ndarray) -> float:
        try:
            ll = batch.log_evidence(probe.params(z))
        except (ValueError, FloatingPointError, OverflowError):
            return 1e12
        return -ll + 0.5 * float((((z - centre) / sd) ** 2).sum()) if math.isfinite(ll) else 1e12

    lp = -objective(z_hat)
    if not len(active):
        return replace(probe, cov=np.zeros((0, 0)), log_posterior=lp)
    # the likelihood's curvature (the Hessian less the prior's precision); in a direction in
    # which it curves the wrong way (a saddle, or the grid's kinks) the quadratic says nothing
    # and the law does not spread: it is held at the MAP there (a curvature HOLD times the
    # largest), so it is never wider than the prior in any direction
    cov = laplace_covariance(_hessian(objective, z_hat), 1.0 / sd**2)
    return replace(probe, cov=cov, log_posterior=lp)


def laplace_covariance(hessian: np.ndarray, prior_precision: np.ndarray) -> np.ndarray:
    """The Laplace law's covariance from the Hessian of the negative log posterior and the
    prior's precisions (a vector): the likelihood's part ``hessian − diag(prior_precision)``
    with its negative eigenvalues (wrong-way directions) replaced by ``HOLD`` times the largest
    (the law held at the MAP there), plus the prior's precision, inverted."""
    precision = np.diag(np.asarray(prior_precision, dtype=float))
    h = (np.asarray(hessian, dtype=float) + np.asarray(hessian, dtype=float).T) / 2
    vals, vecs = np.linalg.eigh(h - precision)
    top = max(float(np.abs(vals).max()), float(precision.max()))
    curvature = (vecs * np.where(vals < 0.0, HOLD * top, vals)) @ vecs.T
    cov = np.linalg.inv(curvature + precision)
    return (cov + cov.T) / 2


def _options(max_iter: int) -> dict[str, float]:
    # the objective is a log posterior of order 1e3: 1e-9 relative is far below its noise
    return {"maxiter": max_iter, "ftol": 1e-9, "gtol": 1e-4}


@dataclass(frozen=True)
class _Optimum:
    x: np.ndarray
    fun: float
    runs: int
    converged: bool


def _converge(
    objective: Callable[[np.ndarray], float],
    z0: np.ndarray,
    max_iter: int,
    run_iter: int | None = None,
) -> _Optimum:
    """The minimum of `objective` by L-BFGS-B (finite-difference gradients), restarted from
    where each run stopped until a run stops on its own (before its iteration cap) having lowered
    it by less than ``RESTART_TOL``. `max_iter` is the budget of iterations over all the runs,
    `run_iter` the cap of one run (None: what is left of the budget); at most ``MAX_RUNS`` runs.
    One run can stop well short on a pilot's log posterior while reporting success (its
    curvature memory built on finite-difference gradients); a fresh start from there goes on
    (docs/validity.md, "hawkes 43"). Converged: the last run stopped on its own and moved it
    less than ``RESTART_TOL``; not converged: the budget or the runs ran out first."""
    x, fun, runs, left = np.asarray(z0, dtype=float), math.inf, 0, max_iter
    while runs < MAX_RUNS and left > 0:
        cap = left if run_iter is None else min(run_iter, left)
        r = minimize(objective, x, method="L-BFGS-B", options=_options(cap))
        runs += 1
        left -= max(int(r.nit), 1)
        gain = fun - float(r.fun)
        if gain > 0:
            x, fun = np.asarray(r.x, dtype=float), float(r.fun)
        if gain < RESTART_TOL and r.nit < cap:
            return _Optimum(x, fun, runs, True)
    return _Optimum(x, fun, runs, False)


def _posterior_sd(objective: Callable[[np.ndarray], float], z: np.ndarray) -> np.ndarray:
    """sqrt(diag(H^-1)), H the central-difference Hessian of `objective` at `z`."""
    hess = _hessian(objective, z)
    try:
        cov = np.linalg.inv(hess)
    except np.linalg.LinAlgError:
        return np.full(len(z), math.nan)
    d = np.diag(cov)
    return np.where(d > 0, np.sqrt(np.abs(d)), math.nan)


def _hessian(objective: Callable[[np.ndarray], float], z: np.ndarray) -> np.ndarray:
    """The central-difference Hessian of `objective` at `z` (step 1e-3)."""
    n = len(z)
    h = 1e-3
    f0 = objective(z)
    hess = np.empty((n, n))
    fp = np.empty(n)
    fm = np.empty(n)
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        fp[i] = objective(z + e)
        fm[i] = objective(z - e)
        hess[i, i] = (fp[i] - 2 * f0 + fm[i]) / h**2
    for i in range(n):
        for j in range(i + 1, n):
            ei = np.zeros(n)
            ej = np.zeros(n)
            ei[i] = h
            ej[j] = h
            v = (
                objective(z + ei + ej)
                - objective(z + ei - ej)
                - objective(z - ei + ej)
                + objective(z - ei - ej)
            ) / (4 * h * h)
            hess[i, j] = hess[j, i] = v
    return hess


__all__ = [
    "COMMAND_WEIGHTS",
    "IDENTIFIED_RATIO",
    "DynamicsFit",
    "Free",
    "ParameterLaplace",
    "PersonData",
    "WeightChoice",
    "choose_command_weight",
    "fit_dynamics",
    "fit_laplace",
    "free_parameters",
    "has_exposures",
    "kinds_seen",
    "laplace_covariance",
    "params_from",
    "person_tape",
    "report_log_predictive",
    "run_trial",
    "trial_gaps",
]
