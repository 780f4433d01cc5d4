"""How well the filter measures a known trust: the validity table (``sartrust validate``,
``bench/validity.py``).

For one generator (app.validity.generators) at one command rate, a *cell*:

1. a pilot's practice (trials without a drop, trust reported after each) grounds theta, as a
   study's ``theta_pop`` is obtained from a pilot;
2. synthetic participants play a sequence of trials (trust carries over between them); half of
   them see R1's trust drop at a time inside one trial;
3. every method estimates both robots' trust at every window end, on the same trials: the filter
   (in one or more configurations) and three baselines (a constant at the reported trust, a
   regression of trust on recent command counts, a Beta trust model updated on complies and
   refusals, after Guo & Yang 2021);
4. the metrics below are computed against the latent trust at the window ends.

Metrics: ``rmse`` of the trust level over all window ends and both robots; ``mean_rmse`` of the
per-trial average level against the trial's average latent trust; ``corr`` (Pearson) over all
window ends; ``cover80``, the share of window ends whose latent trust lies in the method's 80%
band (posterior quantiles 0.1 and 0.9, each grid point standing for ±0.05 around it); ``delay``,
the median time from R1's latent trust falling below 0.5 to the first window end with a level
below 0.5, over the detected drops; ``detected``, the share of drops so found within their
trial; ``false_alarm``, the share of trials in which R1's latent trust stays at or above 0.6 yet
its level falls below 0.5 at some window end.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Generic, NamedTuple, TypeVar

import numpy as np

from app.trust.design import TrialLog
from app.trust.dynamics_fit import COMMAND_WEIGHTS
from app.trust.grounding import fit_trials
from app.trust.model import DEFAULT_MODEL_NAME
from app.trust.settings import FilterSettings
from app.validity.baselines import (
    CountRegression,
    beta_baseline,
    constant_baseline,
    fixed_baseline,
    population_mean,
)
from app.validity.estimates import HALF_STEP, Estimates, band, trial_windows
from app.validity.generators import (
    ROBOTS,
    calibrate_tempo,
    commands,
    generator_theta,
    participant,
    practice_trials,
)
from app.validity.metrics import Row, score
from app.validity.synthetic import SyntheticParticipant

if TYPE_CHECKING:
    from app.trust.dynamics import DynamicsParams
    from app.trust.dynamics_fit import DynamicsFit, WeightChoice
    from app.trust.selection import ModelChoice
    from app.validity.hawkes import HawkesOracle
    from app.validity.limits_brem import BremOracle
    from app.validity.limits_participants import ParticipantsOracle
    from app.validity.limits_renewal import RenewalOracle

P = TypeVar("P")


# -- the methods -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Grounded(Generic[P]):
    """A method with the parameters it was grounded with: called on a participant, its
    estimates."""

    method: Callable[[P, SyntheticParticipant], Estimates]
    params: P

    def __call__(self, p: SyntheticParticipant) -> Estimates:
        return self.method(self.params, p)


@dataclass(frozen=True)
class FilterConfig:
    """One configuration of the filter, as a protocol would set it, under a name."""

    name: str = "filter"
    settings: FilterSettings = field(default_factory=FilterSettings)
    #: "pilot": theta fitted on the pilot's practice (as a study does); "generator": the theta
    #: that generated the commands (a diagnostic: what grounding costs), paper's model only
    theta_source: str = "pilot"

    def fit(
        self, logs: Sequence[TrialLog], reported: Mapping[str, Mapping[str, float]]
    ) -> dict[str, float]:
        """theta from the pilot's practice."""
        ts = self.settings
        result = fit_trials(logs, reported, robots=ROBOTS, memory=ts.memory, model=ts.model())
        return result.params()

    def grounded(
        self,
        generator: str,
        tempo: float,
        logs: Sequence[TrialLog],
        reported: Mapping[str, Mapping[str, float]],
    ) -> Grounded[Mapping[str, float]]:
        """The method grounded for one cell: theta from the pilot, or the generator's own."""
        if self.theta_source != "generator":
            return Grounded(self.run, self.fit(logs, reported))
        known = generator_theta(generator, tempo)
        if known is None or not self.settings.model().is_default:
            raise ValueError(f"the {generator} generator has no BREM theta of this model to use")
        return Grounded(self.run, known)

    def run(self, theta: Mapping[str, float], p: SyntheticParticipant) -> Estimates:
        ts = self.settings
        filt = ts.make_filter(theta, ROBOTS)
        out = Estimates()
        for trial in p.trials:
            log = trial.log
            filt.start_trial(log.trial, log.start, p.reported)
            for t_k, batch in trial_windows(log, ts.window):
                for e in batch:
                    filt.add(e)
                for r in filt.end_window(t_k):
                    out.add(log.trial, t_k, r.robot, r.trust_level, *band(r.posterior))
            filt.end_trial(log.end)
            if ts.probe_observation:
                filt.observe_probe(trial.probe)
        return out


@dataclass(frozen=True)
class DynamicsConfig:
    """The trust-dynamics model (app.trust.dynamics), grounded on the pilot by its own fit
    (app.trust.dynamics_fit: each pilot trial one person, its report after it)."""

    name: str = "trust-dynamics"
    settings: FilterSettings = field(default_factory=FilterSettings)  # window, memory, probe
    standard_errors: bool = False  # the table uses the MAP; `sartrust fit` gives the SEs
    #: L-BFGS-B iterations over the fit's restarts (app.trust.dynamics_fit._converge), as
    #: `sartrust fit`'s; was 25, where the table's fits stopped unconverged
    max_iter: int = 200
    theta_source: str = "pilot"
    #: free parameters held at their population values (e.g. the extensions, to show the
    #: model without them: constant gains and Poisson commands)
    held: tuple[str, ...] = ()
    #: candidate command weights (app.trust.dynamics_fit.choose_command_weight): the one whose
    #: fit best predicts the held-out pilot reports, cross-validated over `folds` folds of the
    #: pilot's people; empty: the full command likelihood (weight 1), no choice
    command_weights: tuple[float, ...] = COMMAND_WEIGHTS
    folds: int = 2
    #: refit the model at each candidate weight (else: fit once per fold, filter at each weight)
    refit: bool = True
    #: K > 1: the filter averaged over K parameter points drawn from the pilot fit's Laplace
    #: approximation (app.trust.dynamics.DynamicsMixture, each point weighted by its marginal
    #: likelihood of the person's data); 1: the fit's point estimate (MAP)
    parameter_points: int = 1

    def grounded(
        self,
        generator: str,
        tempo: float,
        logs: Sequence[TrialLog],
        reported: Mapping[str, Mapping[str, float]],
    ) -> Grounded[DynamicsParams | tuple[DynamicsParams, ...]]:
        """The model grounded on the pilot of one cell (it has no generator's parameters)."""
        if self.theta_source == "generator":
            raise ValueError("theta source generator: only the paper's model has a generator theta")
        params = self.fit(logs, reported)
        return Grounded(self.run, self.points(logs, reported, params))

    def points(
        self,
        logs: Sequence[TrialLog],
        reported: Mapping[str, Mapping[str, float]],
        params: DynamicsParams,
    ) -> DynamicsParams | tuple[DynamicsParams, ...]:
        """`params` (the pilot's fit), or with ``parameter_points`` K > 1 K draws from that
        fit's Laplace approximation (seed 0)."""
        if self.parameter_points <= 1:
            return params
        from app.trust.dynamics_fit import PersonData, fit_laplace

        key = self._key(logs, reported)
        fit = _WEIGHT_CHOICES[key].fit if key in _WEIGHT_CHOICES else _FULL_FITS[key]
        if fit.params != params:
            raise ValueError("the parameter points must come from the cell's own fit")
        people = [PersonData(log.trial, [log], [reported[log.trial]]) for log in logs]
        ts = self.settings
        laplace = fit_laplace(people, fit, ROBOTS, window=ts.window, memory=ts.memory)
        return tuple(laplace.draws(self.parameter_points, seed=0))

    def fit(
        self, logs: Sequence[TrialLog], reported: Mapping[str, Mapping[str, float]]
    ) -> DynamicsParams:
        from app.trust.dynamics import DynamicsParams
        from app.trust.dynamics_fit import (
            PersonData,
            choose_command_weight,
            fit_dynamics,
            free_parameters,
            has_exposures,
            kinds_seen,
        )

        people = [PersonData(log.trial, [log], [reported[log.trial]]) for log in logs]
        ts = self.settings
        names = None
        if self.held:
            free = free_parameters(DynamicsParams(), kinds_seen(people), has_exposures(people))
            names = [f.name for f in free if f.name not in self.held]
        # the fit at weight 1 is shared by the configurations of a cell that need it
        key = self._key(logs, reported)
        full = _FULL_FITS.get(key)
        if not self.command_weights:
            if full is None:
                full = fit_dynamics(
                    people,
                    ROBOTS,
                    window=ts.window,
                    memory=ts.memory,
                    standard_errors=self.standard_errors,
                    max_iter=self.max_iter,
                    free_names=names,
                )
                _FULL_FITS.clear()
                _FULL_FITS[key] = full
            return full.params
        choice = _WEIGHT_CHOICES.get(key) if self.refit else None
        if choice is not None and tuple(choice.scores) == tuple(map(float, self.command_weights)):
            return choice.fit.params
        choice = choose_command_weight(
            people,
            ROBOTS,
            weights=self.command_weights,
            folds=self.folds,
            refit=self.refit,
            window=ts.window,
            memory=ts.memory,
            max_iter=self.max_iter,
            free_names=names,
            full_fit=full,
        )
        if choice.weight == 1.0 and full is None:
            _FULL_FITS.clear()
            _FULL_FITS[key] = choice.fit
        if self.refit:
            _WEIGHT_CHOICES.clear()
            _WEIGHT_CHOICES[key] = choice
        return choice.fit.params

    def weight_choice(
        self, logs: Sequence[TrialLog], reported: Mapping[str, Mapping[str, float]]
    ) -> WeightChoice:
        """The command-weight choice of this pilot (shared with a fit of the same pilot)."""
        self.fit(logs, reported)
        return _WEIGHT_CHOICES[self._key(logs, reported)]

    def _key(self, logs: Sequence[TrialLog], reported: Mapping[str, Mapping[str, float]]) -> tuple:
        ts = self.settings
        return (
            tuple((log.trial, len(log.events), log.end) for log in logs),
            tuple(sorted((t, tuple(sorted(r.items()))) for t, r in reported.items())),
            self.held,
            self.max_iter,
            ts.window,
            ts.memory,
        )

    def run(
        self, params: DynamicsParams | tuple[DynamicsParams, ...], p: SyntheticParticipant
    ) -> Estimates:
        from app.trust.dynamics import DynamicsFilter, DynamicsMixture
        from app.trust.dynamics_fit import run_trial, trial_gaps

        ts = self.settings
        filt: DynamicsFilter | DynamicsMixture
        if isinstance(params, tuple):
            filt = DynamicsMixture(params, ROBOTS, memory=ts.memory)
        else:
            filt = DynamicsFilter(params, ROBOTS, memory=ts.memory)
        out = Estimates()
        # the real time between the trials (and since the report after practice) by the
        # trials' timestamps, as the live loop takes it from the trial records
        gaps = trial_gaps([t.log for t in p.trials], p.reported_at)
        for k, trial in enumerate(p.trials):
            log = trial.log
            filt.start_trial(log.trial, log.start, p.reported if k == 0 else None, gaps[k])

            def collect(t_k: float, results: list, tid: str = log.trial) -> None:
                for r in results:
                    lo, hi = r.band  # a continuous band: undo the table's half-step widening
                    out.add(tid, t_k, r.robot, r.trust_level, lo + HALF_STEP, hi - HALF_STEP)

            run_trial(filt, log, ts.window, collect)
            if ts.probe_observation:
                filt.observe_report(trial.probe)
        return out


@dataclass(frozen=True)
class RecommendedConfig:
    """``--model recommended``: the paper's filter or trust-dynamics, whichever the pilot's
    held-out reports support (app.trust.selection.choose_model; trust-dynamics with its
    command weight chosen by its own cross-validation, shared with the ``trust-dynamics``
    configuration of the same cell). Its row is named after the choice."""

    name: str = "recommended"
    settings: FilterSettings = field(default_factory=FilterSettings)
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    theta_source: str = "pilot"

    def choose(
        self, logs: Sequence[TrialLog], reported: Mapping[str, Mapping[str, float]]
    ) -> ModelChoice:
        from app.trust.dynamics_fit import PersonData
        from app.trust.selection import choose_model

        people = [PersonData(log.trial, [log], [reported[log.trial]]) for log in logs]
        return choose_model(
            people,
            ROBOTS,
            settings=self.settings,
            weight_choice=self.dynamics.weight_choice(logs, reported),
        )

    def grounded(
        self,
        generator: str,
        tempo: float,
        logs: Sequence[TrialLog],
        reported: Mapping[str, Mapping[str, float]],
    ) -> tuple[ModelChoice, Grounded]:
        from app.trust.registry import PAPER

        choice = self.choose(logs, reported)
        if choice.model == PAPER:
            paper = FilterConfig(self.name, self.settings)
            return choice, Grounded(paper.run, paper.fit(logs, reported))
        params = choice.weight_choice.fit.params
        return choice, Grounded(self.dynamics.run, self.dynamics.points(logs, reported, params))


Method = FilterConfig | DynamicsConfig | RecommendedConfig
#: the last trust-dynamics fit at command weight 1 (a cell's configurations share it)
_FULL_FITS: dict[tuple, DynamicsFit] = {}
#: the last command-weight choice (trust-dynamics and recommended share it)
_WEIGHT_CHOICES: dict[tuple, WeightChoice] = {}


def standard_configs() -> list[FilterConfig]:
    """The paper's filter (protocol defaults), each extension alone (the mixture drift also with a
    larger jump and slow drift, and the paper's with the same larger eps, to tell the two
    apart), then all four combined."""
    return [
        FilterConfig(DEFAULT_MODEL_NAME),
        FilterConfig("type-specific", FilterSettings(effects="type_specific")),
        FilterConfig("+recency+refusal", FilterSettings(statistics=("recency", "refusal"))),
        FilterConfig("probe", FilterSettings(probe_observation=True)),
        FilterConfig("mixture drift", FilterSettings(drift_model="mixture", drift=0.05)),
        FilterConfig(
            "mixture drift, eps 0.1, sd 0.08",
            FilterSettings(drift_model="mixture", drift=0.1, drift_sd=0.08),
        ),
        FilterConfig(f"{DEFAULT_MODEL_NAME}, eps 0.1", FilterSettings(drift=0.1)),
        FilterConfig(
            "all four",
            FilterSettings(
                effects="type_specific",
                statistics=("recency", "refusal"),
                probe_observation=True,
                drift_model="mixture",
                drift=0.05,
            ),
        ),
    ]


# -- a cell -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CellSpec:
    generator: str
    commands: float  # target commands per trial
    participants: int = 24
    trials: int = 4
    pilot: int = 40
    duration: float = 150.0
    seed: int = 0


class CellData(NamedTuple):
    """A cell's synthetic data, the same for every method: the generator's tempo, the pilot's
    practice trials with the trust reported after each, and the participants."""

    tempo: float
    pilot: list[TrialLog]
    reported: dict[str, dict[str, float]]
    people: list[SyntheticParticipant]


def cell_data(spec: CellSpec) -> CellData:
    """The cell's data, drawn from its seed (every run of the cell draws the same)."""
    rng = np.random.default_rng([spec.seed, _gen_code(spec.generator), int(spec.commands * 10)])
    tempo = calibrate_tempo(spec.generator, spec.commands, rng, duration=spec.duration)
    pilot, reported = practice_trials(
        spec.generator, spec.pilot, rng, tempo=tempo, duration=spec.duration
    )
    people = [
        participant(
            spec.generator,
            f"p{i}",
            rng,
            tempo=tempo,
            n_trials=spec.trials,
            drop=bool(i % 2),
            duration=spec.duration,
        )
        for i in range(spec.participants)
    ]
    return CellData(tempo, pilot, reported, people)


def run_cell(
    spec: CellSpec,
    configs: Sequence[Method] = (FilterConfig(),),
    *,
    baselines: bool = True,
    limits: bool = True,
    log: Callable[[str], None] | None = None,
) -> list[Row]:
    """Every method's row for one generator at one command rate (see the module docstring)."""
    started = time.perf_counter()
    tempo, pilot_logs, pilot_reported, people = cell_data(spec)
    n_commands = float(np.median([commands(t.log) for p in people for t in p.trials]))
    rows = []
    for config in configs:
        name = config.name
        if isinstance(config, RecommendedConfig):
            choice, chosen = config.grounded(spec.generator, tempo, pilot_logs, pilot_reported)
            name = f"{config.name} ({choice.model})"
            if log is not None:
                log(f"{spec.generator} ~{spec.commands:g}: {config.name}: {choice.reason}")
            est = [chosen(p) for p in people]
        elif isinstance(config, DynamicsConfig):
            dynamics = config.grounded(spec.generator, tempo, pilot_logs, pilot_reported)
            if log is not None:
                pts = dynamics.params
                fitted = (pts[0] if isinstance(pts, tuple) else pts).to_dict()
                k = f" ({len(pts)} points of its Laplace)" if isinstance(pts, tuple) else ""
                log(f"{spec.generator} ~{spec.commands:g}: {config.name} fitted {fitted}{k}")
            est = [dynamics(p) for p in people]
        else:
            brem = config.grounded(spec.generator, tempo, pilot_logs, pilot_reported)
            est = [brem(p) for p in people]
        rows.append(score(spec.generator, n_commands, name, people, est))
    if baselines:
        window = configs[0].settings.window if configs else 10.0
        rows.append(
            score(
                spec.generator,
                n_commands,
                "constant",
                people,
                [constant_baseline(p, window) for p in people],
            )
        )
        for name, value in (
            ("constant 0.5", 0.5),
            ("population mean", population_mean(pilot_reported)),
        ):
            rows.append(
                score(
                    spec.generator,
                    n_commands,
                    name,
                    people,
                    [fixed_baseline(p, value, window) for p in people],
                )
            )
        reg = CountRegression.fit(pilot_logs, pilot_reported, window)
        rows.append(
            score(
                spec.generator,
                n_commands,
                "count regression",
                people,
                [reg.run(p, window) for p in people],
            )
        )
        rows.append(
            score(
                spec.generator,
                n_commands,
                "beta",
                people,
                [beta_baseline(p, window) for p in people],
            )
        )
    if limits:
        window = configs[0].settings.window if configs else 10.0
        oracle = limit_method(spec.generator, tempo, spec.seed)
        if oracle is not None:
            est = [oracle.run(p, window) for p in people]
            rows.append(score(spec.generator, n_commands, LIMIT, people, est))
        # a configuration that reads the per-trial probes sees more: its own limit beside
        if any(c.settings.probe_observation for c in configs):
            oracle = limit_method(spec.generator, tempo, spec.seed, probes=True)
            if oracle is not None:
                est = [oracle.run(p, window) for p in people]
                rows.append(score(spec.generator, n_commands, LIMIT_PROBES, people, est))
    limit = next((r.rmse for r in rows if r.method == LIMIT), None)
    if limit is not None:
        rows = [replace(r, gap=r.rmse - limit) for r in rows]
    if log is not None:
        log(
            f"{spec.generator} ~{spec.commands:g} commands/trial (median {n_commands:g}): "
            f"{len(rows)} methods on {spec.participants} participants x {spec.trials} trials "
            f"in {time.perf_counter() - started:.1f} s"
        )
    return rows


#: the method name of a generator's exact posterior (the limit of any method on its data)
LIMIT = "limit (exact posterior)"
#: the same with the per-trial probes read too (the limit of the ``probe`` configurations)
LIMIT_PROBES = "limit with probes (exact posterior)"


def limit_method(
    generator: str, tempo: float, seed: int = 0, *, probes: bool = False
) -> HawkesOracle | BremOracle | RenewalOracle | ParticipantsOracle | None:
    """The exact posterior of a generator whose posterior can be computed, or None (with
    `probes`: the posterior that also reads each trial's probe, where built)."""
    if generator == "hawkes" and not probes:
        from app.validity.hawkes import HawkesOracle

        return HawkesOracle(tempo, seed=seed)
    if generator == "brem":
        from app.validity.limits_brem import BremOracle

        return BremOracle(tempo, probes=probes)
    if generator == "renewal":
        from app.validity.limits_renewal import RenewalOracle

        return RenewalOracle(tempo, probes=probes)
    if generator == "participants":
        from app.validity.limits_participants import ParticipantsOracle

        return ParticipantsOracle(tempo, seed=seed, probes=probes)
    return None


def _gen_code(name: str) -> int:
    return sum(ord(c) for c in name)


__all__ = [
    "LIMIT",
    "LIMIT_PROBES",
    "CellData",
    "CellSpec",
    "DynamicsConfig",
    "FilterConfig",
    "Method",
    "RecommendedConfig",
    "cell_data",
    "limit_method",
    "run_cell",
    "standard_configs",
]
