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

import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from app.trust.design import TrialLog
from app.trust.events import COMPLY, HUMAN, INQUIRE, INSTRUCT, REFUSE
from app.trust.filter import DRIFT_SD, PROBE_SD, TrustFilter, window_bounds
from app.trust.grounding import fit_trials
from app.trust.model import DEFAULT_MODEL, DEFAULT_MODEL_NAME, ModelSpec
from app.trust.risk import GRID
from app.validity.generators import (
    DROP_THRESHOLD,
    HIGH_TRUST,
    ROBOTS,
    SyntheticParticipant,
    calibrate_tempo,
    commands,
    generator_theta,
    participant,
    practice_trials,
)

#: Half the grid step: a grid point stands for trust within this of it (coverage).
HALF_STEP = 0.05
BAND = (0.1, 0.9)


@dataclass(frozen=True)
class Estimates:
    """One method's estimates at every window end of one participant's trials."""

    trial: list[str] = field(default_factory=list)
    time: list[float] = field(default_factory=list)
    robot: list[str] = field(default_factory=list)
    level: list[float] = field(default_factory=list)
    lo: list[float] = field(default_factory=list)  # NaN: the method has no band
    hi: list[float] = field(default_factory=list)

    def add(self, trial: str, t: float, robot: str, level: float, lo=math.nan, hi=math.nan):
        self.trial.append(trial)
        self.time.append(t)
        self.robot.append(robot)
        self.level.append(float(level))
        self.lo.append(float(lo))
        self.hi.append(float(hi))


def _windows(log: TrialLog, window: float) -> Iterator[tuple[float, list]]:
    """(t_k, the events of window k) of a trial."""
    events, i = log.events, 0
    for t_k in window_bounds(log.start, log.end, window):
        batch = []
        while i < len(events) and events[i].time <= t_k:
            batch.append(events[i])
            i += 1
        yield t_k, batch


def band(posterior: np.ndarray, grid: np.ndarray = GRID) -> tuple[float, float]:
    """The central 80% band of a grid posterior: its 0.1 and 0.9 quantiles."""
    cdf = np.cumsum(posterior)
    lo = grid[int(np.searchsorted(cdf, BAND[0] - 1e-12))]
    hi = grid[int(np.searchsorted(cdf, BAND[1] - 1e-12))]
    return float(lo), float(hi)


# -- the methods -----------------------------------------------------------------------------
@dataclass(frozen=True)
class FilterConfig:
    """One configuration of the filter, as a protocol would set it."""

    name: str = "filter"
    window: float = 10.0
    memory: float = 30.0
    drift: float = 0.02
    prior: str = "reported"
    prior_sd: float = 0.15
    carry_over: bool = True
    model: ModelSpec = DEFAULT_MODEL
    drift_model: str = "uniform"
    drift_sd: float = DRIFT_SD
    probe: bool = False  # the per-trial probe as an observation (needs carry_over to matter)
    probe_sd: float = PROBE_SD
    #: "pilot": theta fitted on the pilot's practice (as a study does); "generator": the theta
    #: that generated the commands (a diagnostic: what grounding costs), paper's model only
    theta_source: str = "pilot"

    def filter_kwargs(self) -> dict[str, object]:
        return {
            "memory": self.memory,
            "drift": self.drift,
            "prior": self.prior,
            "prior_sd": self.prior_sd,
            "carry_over": self.carry_over,
            "model": self.model,
            "drift_model": self.drift_model,
            "drift_sd": self.drift_sd,
            "probe_sd": self.probe_sd,
        }

    def fit(self, logs: Sequence[TrialLog], reported: Mapping[str, Mapping[str, float]]):
        """theta from the pilot's practice."""
        result = fit_trials(logs, reported, robots=ROBOTS, memory=self.memory, model=self.model)
        return result.params()

    def run(self, theta: Mapping[str, float], p: SyntheticParticipant) -> Estimates:
        filt = TrustFilter(theta, ROBOTS, **self.filter_kwargs())  # type: ignore[arg-type]
        out = Estimates()
        for trial in p.trials:
            log = trial.log
            filt.start_trial(log.trial, log.start, p.reported)
            for t_k, batch in _windows(log, self.window):
                for e in batch:
                    filt.add(e)
                for r in filt.end_window(t_k):
                    out.add(log.trial, t_k, r.robot, r.trust_level, *band(r.posterior))
            filt.end_trial(log.end)
            if self.probe:
                filt.observe_probe(trial.probe)
        return out


def standard_configs() -> list[FilterConfig]:
    """The paper's filter (protocol defaults), each extension alone (the mixture drift also with a
    larger jump and slow drift, and the paper's with the same larger eps, to tell the two
    apart), then all four combined."""
    typed = ModelSpec("type_specific")
    stats = ModelSpec("shared", ("recency", "refusal"))
    return [
        FilterConfig(DEFAULT_MODEL_NAME),
        FilterConfig("type-specific", model=typed),
        FilterConfig("+recency+refusal", model=stats),
        FilterConfig("probe", probe=True),
        FilterConfig("mixture drift", drift_model="mixture", drift=0.05),
        FilterConfig(
            "mixture drift, eps 0.1, sd 0.08", drift_model="mixture", drift=0.1, drift_sd=0.08
        ),
        FilterConfig(f"{DEFAULT_MODEL_NAME}, eps 0.1", drift=0.1),
        FilterConfig(
            "all four",
            model=ModelSpec("type_specific", ("recency", "refusal")),
            probe=True,
            drift_model="mixture",
            drift=0.05,
        ),
    ]


def constant_baseline(p: SyntheticParticipant, window: float = 10.0) -> Estimates:
    """The trust reported after practice, held for every window of every trial."""
    out = Estimates()
    for trial in p.trials:
        for t_k, _ in _windows(trial.log, window):
            for r in ROBOTS:
                out.add(trial.log.trial, t_k, r, p.reported[r])
    return out


def _counts(log: TrialLog, robot: str, t: float, memory: float) -> tuple[int, int]:
    inq = ins = 0
    for e in log.events:
        if t - memory < e.time <= t and e.sender == HUMAN and e.receiver == robot:
            inq += e.type == INQUIRE
            ins += e.type == INSTRUCT
    return inq, ins


@dataclass(frozen=True)
class CountRegression:
    """Trust = a + b·(inquiries) + c·(instructions) to the robot in the last `memory` seconds,
    fitted by least squares on the pilot's practice windows against the reported trust."""

    coef: tuple[float, float, float]
    memory: float = 30.0

    @classmethod
    def fit(
        cls,
        logs: Sequence[TrialLog],
        reported: Mapping[str, Mapping[str, float]],
        window: float = 10.0,
        memory: float = 30.0,
    ) -> CountRegression:
        rows, y = [], []
        for log in logs:
            for t_k, _ in _windows(log, window):
                for r in ROBOTS:
                    rows.append((1.0, *_counts(log, r, t_k, memory)))
                    y.append(reported[log.trial][r])
        coef, *_ = np.linalg.lstsq(np.array(rows), np.array(y), rcond=None)
        return cls((float(coef[0]), float(coef[1]), float(coef[2])), memory)

    def run(self, p: SyntheticParticipant, window: float = 10.0) -> Estimates:
        a, b, c = self.coef
        out = Estimates()
        for trial in p.trials:
            for t_k, _ in _windows(trial.log, window):
                for r in ROBOTS:
                    inq, ins = _counts(trial.log, r, t_k, self.memory)
                    out.add(trial.log.trial, t_k, r, min(max(a + b * inq + c * ins, 0.0), 1.0))
        return out


#: The Beta model's prior strength (in outcomes) around the reported trust.
BETA_PRIOR_STRENGTH = 5.0


def beta_baseline(
    p: SyntheticParticipant,
    window: float = 10.0,
    strength: float = BETA_PRIOR_STRENGTH,
    w_success: float = 1.0,
    w_failure: float = 1.0,
) -> Estimates:
    """Trust ~ Beta(alpha, beta) (Guo & Yang 2021): alpha grows by `w_success` at each comply,
    beta by `w_failure` at each refuse; starts at mean = the reported trust with `strength`
    outcomes' weight, and carries over between trials."""
    from scipy.stats import beta as beta_dist

    ab = {r: [strength * p.reported[r], strength * (1.0 - p.reported[r])] for r in ROBOTS}
    for r in ROBOTS:  # a report of 0 or 1 keeps a proper Beta
        ab[r] = [max(ab[r][0], 0.05), max(ab[r][1], 0.05)]
    out = Estimates()
    for trial in p.trials:
        for t_k, batch in _windows(trial.log, window):
            for e in batch:
                if e.receiver == HUMAN and e.sender in ab:
                    if e.type == COMPLY:
                        ab[e.sender][0] += w_success
                    elif e.type == REFUSE:
                        ab[e.sender][1] += w_failure
            for r in ROBOTS:
                a, b = ab[r]
                lo, hi = beta_dist.ppf(BAND, a, b)
                # the grid methods' band is widened by half a step; a continuous band is not
                out.add(trial.log.trial, t_k, r, a / (a + b), lo + HALF_STEP, hi - HALF_STEP)
    return out


# -- the metrics -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Row:
    generator: str
    commands: float  # median commands per trial
    method: str
    rmse: float
    mean_rmse: float
    corr: float
    cover80: float  # NaN: no band
    delay: float  # median s; NaN: nothing detected
    detected: float
    false_alarm: float
    n_windows: int
    n_drops: int
    n_quiet: int  # trials without a drop with a window end where R1's latent trust >= 0.6

    def as_dict(self) -> dict[str, object]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def score(
    generator: str,
    n_commands: float,
    method: str,
    people: Sequence[SyntheticParticipant],
    estimates: Sequence[Estimates],
) -> Row:
    """The metrics of one method over the participants of a cell."""
    err, lv, tv, inside, has_band = [], [], [], [], False
    mean_err = []
    delays, n_drops, n_detected, n_quiet, n_alarms = [], 0, 0, 0, 0
    for p, est in zip(people, estimates, strict=True):
        by_trial = {t.log.trial: t for t in p.trials}
        rows: dict[tuple[str, str], list[int]] = {}
        for i, (tid, robot) in enumerate(zip(est.trial, est.robot, strict=True)):
            rows.setdefault((tid, robot), []).append(i)
        for (tid, robot), idx in rows.items():
            trial = by_trial[tid]
            truth = [trial.truth.at(est.time[i])[robot] for i in idx]
            level = [est.level[i] for i in idx]
            for i, g, x in zip(idx, truth, level, strict=True):
                err.append(x - g)
                lv.append(x)
                tv.append(g)
                if not math.isnan(est.lo[i]):
                    has_band = True
                    inside.append(
                        est.lo[i] - HALF_STEP <= g + 1e-12 and g <= est.hi[i] + HALF_STEP + 1e-12
                    )
            mean_err.append(float(np.mean(level) - np.mean(truth)))
            if robot != "R1":
                continue
            times = [est.time[i] for i in idx]
            threshold = trial.drop_threshold()
            if trial.drop_at is not None and threshold is not None:
                if any(t >= trial.drop_at for t in times):
                    n_drops += 1
                    hit = next(
                        (
                            t
                            for t, x in zip(times, level, strict=True)
                            if t >= trial.drop_at and x < threshold
                        ),
                        None,
                    )
                    if hit is not None:
                        n_detected += 1
                        delays.append(hit - trial.drop_at)
            else:
                high = [x for g, x in zip(truth, level, strict=True) if g >= HIGH_TRUST]
                if high:
                    n_quiet += 1
                    n_alarms += any(x < DROP_THRESHOLD for x in high)
    lv_a, tv_a = np.array(lv), np.array(tv)
    corr = float(np.corrcoef(lv_a, tv_a)[0, 1]) if lv_a.std() > 0 and tv_a.std() > 0 else math.nan
    return Row(
        generator=generator,
        commands=n_commands,
        method=method,
        rmse=float(np.sqrt(np.mean(np.square(err)))),
        mean_rmse=float(np.sqrt(np.mean(np.square(mean_err)))),
        corr=corr,
        cover80=float(np.mean(inside)) if has_band else math.nan,
        delay=float(np.median(delays)) if delays else math.nan,
        detected=n_detected / n_drops if n_drops else math.nan,
        false_alarm=n_alarms / n_quiet if n_quiet else math.nan,
        n_windows=len(err),
        n_drops=n_drops,
        n_quiet=n_quiet,
    )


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


BASELINES = ("constant", "count regression", "beta")


def run_cell(
    spec: CellSpec,
    configs: Sequence[FilterConfig] = (FilterConfig(),),
    *,
    baselines: bool = True,
    log: Callable[[str], None] | None = None,
) -> list[Row]:
    """Every method's row for one generator at one command rate (see the module docstring)."""
    started = time.perf_counter()
    rng = np.random.default_rng([spec.seed, _gen_code(spec.generator), int(spec.commands * 10)])
    tempo = calibrate_tempo(spec.generator, spec.commands, rng, duration=spec.duration)
    pilot_logs, pilot_reported = practice_trials(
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
    n_commands = float(np.median([commands(t.log) for p in people for t in p.trials]))
    rows = []
    for config in configs:
        if config.theta_source == "generator":
            known = generator_theta(spec.generator, tempo)
            if known is None or not config.model.is_default:
                raise ValueError(
                    f"the {spec.generator} generator has no BREM theta of this model to use"
                )
            theta: Mapping[str, float] = known
        else:
            theta = config.fit(pilot_logs, pilot_reported)
        est = [config.run(theta, p) for p in people]
        rows.append(score(spec.generator, n_commands, config.name, people, est))
    if baselines:
        window = configs[0].window if configs else 10.0
        rows.append(
            score(
                spec.generator,
                n_commands,
                "constant",
                people,
                [constant_baseline(p, window) for p in people],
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
    if log is not None:
        log(
            f"{spec.generator} ~{spec.commands:g} commands/trial (median {n_commands:g}): "
            f"{len(rows)} methods on {spec.participants} participants x {spec.trials} trials "
            f"in {time.perf_counter() - started:.1f} s"
        )
    return rows


def _gen_code(name: str) -> int:
    return sum(ord(c) for c in name)


# -- the table ---------------------------------------------------------------------------------
COLUMNS = (
    ("generator", "generator"),
    ("commands", "commands/trial"),
    ("method", "method"),
    ("rmse", "RMSE"),
    ("mean_rmse", "mean RMSE"),
    ("corr", "corr"),
    ("cover80", "80% cover"),
    ("delay", "delay s"),
    ("detected", "detected"),
    ("false_alarm", "false alarms"),
)


def _fmt(key: str, value: object) -> str:
    if isinstance(value, float):
        if math.isnan(value):
            return "—"
        if key in ("cover80", "detected", "false_alarm"):
            return f"{100 * value:.0f}%"
        if key == "delay":
            return f"{value:.0f}"
        if key == "commands":
            return f"{value:g}"
        return f"{value:.3f}"
    return str(value)


def markdown_table(rows: Sequence[Row]) -> str:
    lines = [
        "| " + " | ".join(title for _, title in COLUMNS) + " |",
        "|" + "|".join("---" for _ in COLUMNS) + "|",
    ]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(k, getattr(row, k)) for k, _ in COLUMNS) + " |")
    return "\n".join(lines)


__all__ = [
    "BASELINES",
    "CellSpec",
    "CountRegression",
    "Estimates",
    "FilterConfig",
    "Row",
    "band",
    "beta_baseline",
    "constant_baseline",
    "markdown_table",
    "run_cell",
    "score",
    "standard_configs",
]
