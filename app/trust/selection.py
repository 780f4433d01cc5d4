"""Which trust model a pilot supports (``recommended``): the paper's or trust-dynamics, chosen
by how well each predicts the pilot's reports when they are held out.

The only measurement of trust a lab has is what people report, so the choice is made on the
reports and nothing else (never on a latent trust). The pilot's people are split into
``MODEL_FOLDS`` (5) folds (every 5th person); on each fold, each model is fitted on the other
folds' people and predicts the fold's reports from their events alone. Five folds, not two:
with training sets of half a pilot of 40 the larger model is fitted on 20 people and scored
worse than it is when fitted on all 40 (on the saved pilots of docs/validity.md two folds kept
the paper's model on `renewal` at 12 commands, five choose trust-dynamics there and still the
paper's on `brem`):

- ``li-zhang-2024`` (docs/model.md §1-9): theta by the paper's fit of the training trials
  (app.trust.grounding.fit_trials), then its filter over the held-out person's trials (carried
  over between them), from the reported prior centred on the report before the first trial if
  there is one, else on the training reports' mean; the prediction of a report after a trial
  is the posterior mean at the trial's end;
- ``trust-dynamics`` (docs/model.md §10): at the command weight chosen by its own
  cross-validation (app.trust.dynamics_fit.choose_command_weight, on its own two folds), the
  parameters fitted on the training folds at that weight, its filter over the held-out
  person's trials without their reports; the prediction is again the posterior mean at the
  trial's end.

The score is the held-out **report RMSE** of each model's posterior mean. A report is the trust
at its time plus a noise of its own, the same whichever model predicts it, so the paired
difference of held-out squared errors estimates the difference of the two models' mean squared
errors against the trust itself (in the pilot's conditions), which is what the estimate is for.
The model with the lower held-out squared error is chosen — the difference averaged per person,
no margin toward either (the lower estimated risk; a tie goes to the paper's). Its standard
error over the people is reported beside it, so a reader sees how sure the pilot is. (Before,
trust-dynamics had to win by one standard error: with a pilot of one noisy report per person
that kept the paper's model wherever the two were within noise, also where trust-dynamics
followed the latent trust much better.)

The held-out **log predictive density of the reports** is reported beside it (not used for
the choice): the probability each model gives the answer's 0.1-wide bin, its trust integrated
over the posterior at the report — a proper score of the band as well as the mean.
trust-dynamics' is its own report model (``report_log_predictive``); the paper's filter has no
report model, so it is given the same one (the answer is the trust at the trial's end plus
``N(0, s²)``), ``s`` fitted on the training folds (``fit_report_sd``, searched in
``REPORT_SD_BOUNDS``; it goes to the lower bound when the posterior alone is as wide as the
reports' spread). If the paper's model cannot be fitted on a fold (app.trust.errors), it is not
a candidate and trust-dynamics is chosen, with the reason.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from app.constants import ROBOTS
from app.trust.design import TrialLog
from app.trust.dynamics import report_likelihood
from app.trust.dynamics_fit import (
    COMMAND_WEIGHTS,
    PersonData,
    WeightChoice,
    choose_command_weight,
    fit_dynamics,
    report_log_predictive,
    run_trial,
    trial_gaps,
)
from app.trust.errors import TrustModelError
from app.trust.events import HUMAN
from app.trust.offline import window_bounds
from app.trust.registry import DYNAMICS, PAPER
from app.trust.risk import GRID
from app.trust.settings import FilterSettings

if TYPE_CHECKING:
    from app.trust.dynamics import DynamicsParams

#: one person's predictions: per trial, the predicted report per robot (None: no report to predict)
Predictions = list[dict[str, float] | None]
#: one person's posteriors at each trial's end, per robot (None: no window)
Posteriors = list[dict[str, np.ndarray] | None]
#: the folds of the choice between the models (every MODEL_FOLDS-th person): training sets of
#: four fifths of the pilot, so the larger model is scored nearly as fitted on the whole pilot
MODEL_FOLDS = 5
#: the range searched for the paper's filter's report sd (fit_report_sd)
REPORT_SD_BOUNDS = (0.02, 0.5)


@dataclass(frozen=True)
class ModelChoice:
    """The model a pilot's held-out reports support, and why."""

    model: str  # PAPER or DYNAMICS
    rmse: dict[str, float]  # model -> held-out report RMSE (NaN: could not be fitted)
    difference: float  # mean per-person squared error, paper minus trust-dynamics
    se: float  # its standard error over the people
    people: int
    reports: int
    folds: int
    reason: str
    weight_choice: WeightChoice  # trust-dynamics' command weight, chosen by its own CV
    #: model -> summed held-out report log predictive (NaN: could not be fitted)
    log_predictive: dict[str, float] = field(default_factory=dict)
    log_predictive_difference: float = math.nan  # per person, trust-dynamics minus paper
    log_predictive_se: float = math.nan
    paper_report_sd: tuple[float, ...] = ()  # the paper's report sd fitted on each fold

    @property
    def command_weight(self) -> float:
        return self.weight_choice.weight

    def to_dict(self) -> dict[str, object]:
        def num(v: float) -> float | None:
            return None if math.isnan(v) else v

        return {
            "model": self.model,
            "score": "held-out report RMSE",
            "held_out_report_rmse": {k: num(v) for k, v in self.rmse.items()},
            "squared_error_difference": num(self.difference),
            "squared_error_difference_se": num(self.se),
            "held_out_report_log_predictive": {k: num(v) for k, v in self.log_predictive.items()},
            "log_predictive_difference": num(self.log_predictive_difference),
            "log_predictive_difference_se": num(self.log_predictive_se),
            "paper_report_sd": list(self.paper_report_sd),
            "people": self.people,
            "reports": self.reports,
            "folds": self.folds,
            "reason": self.reason,
            "command_weight_choice": self.weight_choice.to_dict(),
        }


def paper_posteriors(
    theta: Mapping[str, float],
    people: Sequence[PersonData],
    robots: Sequence[str],
    settings: FilterSettings,
    g0: Mapping[str, float],
    human: str = HUMAN,
) -> list[Posteriors]:
    """Per person, the paper's filter's posterior over its grid (app.trust.risk.GRID) at each
    trial's end, starting from the person's initial report or `g0`, carried over between the
    person's trials."""
    out: list[Posteriors] = []
    for p in people:
        filt = settings.make_filter(theta, robots, carry_over=True, human=human)
        mine: Posteriors = []
        for k, trial in enumerate(p.trials):
            start = dict(p.initial) if (k == 0 and p.initial) else dict(g0)
            filt.start_trial(trial.trial, trial.start, {r: start[r] for r in robots})
            events, i = trial.events, 0
            last: dict[str, np.ndarray] = {}
            for t_k in window_bounds(trial.start, trial.end, settings.window):
                while i < len(events) and events[i].time <= t_k:
                    filt.add(events[i])
                    i += 1
                for r in filt.end_window(t_k):
                    last[r.robot] = np.array(r.posterior, dtype=float)
            filt.end_trial(trial.end)
            mine.append(last or None)
        out.append(mine)
    return out


def paper_predictions(
    theta: Mapping[str, float],
    people: Sequence[PersonData],
    robots: Sequence[str],
    settings: FilterSettings,
    g0: Mapping[str, float],
    human: str = HUMAN,
) -> list[Predictions]:
    """Per person, the paper's filter's posterior mean at each trial's end (the report it
    predicts), starting from the person's initial report or `g0`."""
    return [_means(mine) for mine in paper_posteriors(theta, people, robots, settings, g0, human)]


def _means(posteriors: Posteriors) -> Predictions:
    return [
        None if post is None else {r: float(GRID @ q) for r, q in post.items()}
        for post in posteriors
    ]


def paper_report_log_predictive(
    person: PersonData, posteriors: Posteriors, report_sd: float
) -> float:
    """``log p(the person's reports | the events)`` under the paper's filter with a report
    model: the answer (0-10, divided by 10) is the trust at the trial's end plus
    ``N(0, report_sd²)``, read as the probability of its bin on the scale (the same report
    model as trust-dynamics', app.trust.dynamics.report_likelihood), the trust integrated
    over the filter's posterior at the trial's end. The paper's filter treats each robot
    apart, so the robots' reports are independent given the events."""
    total = 0.0
    for k, report in enumerate(person.reports):
        post = posteriors[k] if k < len(posteriors) else None
        if not report or not post:
            continue
        for robot in sorted(report):
            if robot in post:
                like = report_likelihood(float(report[robot]), report_sd, GRID)
                total += math.log(max(float(post[robot] @ like), 1e-300))
    return total


def fit_report_sd(people: Sequence[PersonData], posteriors: Sequence[Posteriors]) -> float:
    """The paper's filter's report sd that best predicts the (training) people's reports: the
    maximum of the summed paper_report_log_predictive over ``REPORT_SD_BOUNDS`` (bounded
    scalar search on log sd)."""
    from scipy.optimize import minimize_scalar

    def loss(z: float) -> float:
        sd = math.exp(z)
        return -sum(
            paper_report_log_predictive(p, post, sd)
            for p, post in zip(people, posteriors, strict=True)
        )

    lo, hi = (math.log(b) for b in REPORT_SD_BOUNDS)
    res = minimize_scalar(loss, bounds=(lo, hi), method="bounded", options={"xatol": 1e-4})
    return float(math.exp(res.x))


def dynamics_predictions(
    params: DynamicsParams,
    people: Sequence[PersonData],
    robots: Sequence[str],
    *,
    window: float = 10.0,
    memory: float = 30.0,
    human: str = HUMAN,
) -> list[Predictions]:
    """Per person, the trust-dynamics filter's posterior mean at each trial's end, from the
    events and outcomes alone (the reports after the trials are not read)."""
    from app.trust.dynamics import DynamicsFilter

    out: list[Predictions] = []
    for p in people:
        filt = DynamicsFilter(params, robots, human=human, memory=memory)
        mine: Predictions = []
        gaps = trial_gaps(p.trials, p.initial_at if p.initial else None)
        for k, trial in enumerate(p.trials):
            filt.start_trial(trial.trial, trial.start, p.initial if k == 0 else None, gaps[k])
            last: dict[str, float] = {}

            def keep(t_k: float, results: list, last: dict[str, float] = last) -> None:
                for r in results:
                    last[r.robot] = float(r.trust_mean)

            run_trial(filt, trial, window, keep)
            mine.append(last or None)
        out.append(mine)
    return out


def squared_errors(person: PersonData, predicted: Predictions) -> list[float]:
    """(prediction − report)² of every report of a person, in trial then robot order."""
    out = []
    for k, report in enumerate(person.reports):
        pred = predicted[k] if k < len(predicted) else None
        if not report or not pred:
            continue
        for robot in sorted(report):
            if robot in pred:
                out.append((pred[robot] - float(report[robot])) ** 2)
    return out


def _reported_trials(
    people: Sequence[PersonData],
) -> tuple[list[TrialLog], dict[str, dict[str, float]]]:
    logs, reported = [], {}
    for p in people:
        for k, t in enumerate(p.trials):
            report = p.reports[k] if k < len(p.reports) else None
            if report:
                logs.append(t)
                reported[t.trial] = {r: float(v) for r, v in report.items()}
    return logs, reported


@dataclass(frozen=True)
class HeldOutScores:
    """Both models' held-out scores on a pilot's people (see the module docstring): per
    person, the log predictive of their reports and the squared errors of the predicted
    reports; the paper's report sd fitted on each fold's training people."""

    log_predictive: dict[str, list[float]]  # model -> per person (NaN: the model failed)
    squared_errors: dict[str, list[list[float]]]  # model -> per person, per report
    paper_report_sd: tuple[float, ...]  # per fold
    folds: int
    failed: str  # why the paper's model could not be fitted ("": it could)


def held_out_scores(
    people: Sequence[PersonData],
    robots: Sequence[str],
    settings: FilterSettings,
    weight_choice: WeightChoice,
    human: str = HUMAN,
) -> HeldOutScores:
    """Each model fitted on the other folds' people predicts each fold's people's reports:
    trust-dynamics with the fold fits of `weight_choice` at its chosen weight, the paper's
    with theta (app.trust.grounding.fit_trials) and a report sd (fit_report_sd) from the
    training people."""
    from app.trust.grounding import fit_trials

    robots = tuple(robots)
    window, memory = settings.window, settings.memory
    folds = weight_choice.folds
    fold_params = weight_choice.fold_params.get(weight_choice.weight, ())
    if len(fold_params) != folds:
        raise ValueError("the command-weight choice holds no fold fits at its weight")
    n = len(people)
    lpd = {PAPER: [math.nan] * n, DYNAMICS: [math.nan] * n}
    sq: dict[str, list[list[float]]] = {PAPER: [[] for _ in people], DYNAMICS: [[] for _ in people]}
    sds: list[float] = []
    failed = ""
    for k in range(folds):
        train = [p for i, p in enumerate(people) if i % folds != k]
        test_idx = [i for i in range(n) if i % folds == k]
        test = [people[i] for i in test_idx]
        params = fold_params[k]
        dyn = dynamics_predictions(params, test, robots, window=window, memory=memory, human=human)
        scores = report_log_predictive(
            params, test, robots, window=window, memory=memory, human=human
        )
        for i, pred, score in zip(test_idx, dyn, scores, strict=True):
            sq[DYNAMICS][i] = squared_errors(people[i], pred)
            lpd[DYNAMICS][i] = float(score)
        if failed:
            continue
        logs, reported = _reported_trials(train)
        try:
            theta = fit_trials(
                logs, reported, robots=robots, human=human, memory=memory, model=settings.model()
            ).params()
        except TrustModelError as exc:
            failed = f"the paper's model could not be fitted on fold {k + 1}: {exc}"
            continue
        g0 = {r: float(np.mean([g[r] for g in reported.values() if r in g])) for r in robots}
        sd = fit_report_sd(train, paper_posteriors(theta, train, robots, settings, g0, human))
        sds.append(sd)
        posts = paper_posteriors(theta, test, robots, settings, g0, human)
        for i, post in zip(test_idx, posts, strict=True):
            sq[PAPER][i] = squared_errors(people[i], _means(post))
            lpd[PAPER][i] = paper_report_log_predictive(people[i], post, sd)
    if failed:
        lpd[PAPER] = [math.nan] * n
        sq[PAPER] = [[] for _ in people]
    return HeldOutScores(lpd, sq, tuple(sds), folds, failed)


def choose_model(
    people: Sequence[PersonData],
    robots: Sequence[str] = ROBOTS,
    *,
    settings: FilterSettings | None = None,
    weights: Sequence[float] = COMMAND_WEIGHTS,
    folds: int = 2,
    refit: bool = True,
    human: str = HUMAN,
    max_iter: int = 200,
    free_names: Sequence[str] | None = None,
    weight_choice: WeightChoice | None = None,
    model_folds: int = MODEL_FOLDS,
) -> ModelChoice:
    """The model the pilot's held-out reports support (see the module docstring). `settings`
    are the paper's filter's (window, memory, drift, prior; default the protocol defaults);
    `weight_choice`, if given, is trust-dynamics' command-weight choice on the same people and
    folds (with its fold fits) and is not repeated. The choice between the models is made on
    `model_folds` folds (at most one per person): where that differs from the weight choice's
    folds, trust-dynamics is refitted on each at the chosen weight."""
    if not people:
        raise ValueError("no people to choose a model on")
    settings = settings or FilterSettings()
    robots = tuple(robots)
    if weight_choice is None:
        weight_choice = choose_command_weight(
            people,
            robots,
            weights=weights,
            folds=folds,
            refit=refit,
            window=settings.window,
            memory=settings.memory,
            human=human,
            max_iter=max_iter,
            free_names=free_names,
        )
    model_folds = max(2, min(int(model_folds), len(people)))
    scored = weight_choice
    if model_folds != weight_choice.folds:
        w = weight_choice.weight
        fits = tuple(
            fit_dynamics(
                [p for i, p in enumerate(people) if i % model_folds != k],
                robots,
                standard_errors=False,
                max_iter=max_iter,
                free_names=free_names,
                command_weight=w,
                window=settings.window,
                memory=settings.memory,
                human=human,
            ).params
            for k in range(model_folds)
        )
        scored = replace(weight_choice, folds=model_folds, fold_params={w: fits})
    held = held_out_scores(people, robots, settings, scored, human)
    return decide(held, weight_choice)


def _paired(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, int]:
    """The mean of the per-person differences a − b and its standard error over the people."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    se = float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else math.inf
    return float(d.mean()), se, len(d)


def decide(held: HeldOutScores, weight_choice: WeightChoice) -> ModelChoice:
    """The choice from the held-out scores: the model whose posterior means predict the
    held-out reports with the lower mean squared error (see the module docstring)."""
    err_dyn, err_paper = held.squared_errors[DYNAMICS], held.squared_errors[PAPER]
    n_reports = sum(len(e) for e in err_dyn)
    if n_reports == 0:
        raise ValueError("no held-out report to score the models on")
    people = len(err_dyn)
    rmse_dyn = math.sqrt(sum(map(sum, err_dyn)) / n_reports)
    lpd_dyn = float(np.sum(held.log_predictive[DYNAMICS]))
    if held.failed:
        return ModelChoice(
            DYNAMICS,
            {PAPER: math.nan, DYNAMICS: rmse_dyn},
            math.nan,
            math.nan,
            people,
            n_reports,
            held.folds,
            held.failed,
            weight_choice,
            {PAPER: math.nan, DYNAMICS: lpd_dyn},
        )
    rmse_paper = math.sqrt(sum(map(sum, err_paper)) / n_reports)
    lpd_paper = float(np.sum(held.log_predictive[PAPER]))
    both = [i for i in range(people) if err_paper[i] and len(err_paper[i]) == len(err_dyn[i])]
    difference, se, n = _paired(
        [float(np.mean(err_paper[i])) for i in both], [float(np.mean(err_dyn[i])) for i in both]
    )
    lpd_difference, lpd_se, _ = _paired(held.log_predictive[DYNAMICS], held.log_predictive[PAPER])
    scores = (
        f"held-out report RMSE {rmse_paper:.4f} ({PAPER}) vs {rmse_dyn:.4f} ({DYNAMICS} at "
        f"command weight {weight_choice.weight:g}); squared-error difference "
        f"{difference:+.4f} ± {se:.4f} (se over {n} people); held-out report log predictive "
        f"{lpd_paper:.2f} (report sd {'/'.join(f'{v:.3f}' for v in held.paper_report_sd)}) vs "
        f"{lpd_dyn:.2f}, per person {lpd_difference:+.4f} ± {lpd_se:.4f}"
    )
    if difference > 0:
        model, why = DYNAMICS, f"{DYNAMICS} predicts the held-out reports with less error: "
    else:
        model, why = PAPER, f"{DYNAMICS} does not predict the held-out reports with less error: "
    return ModelChoice(
        model,
        {PAPER: rmse_paper, DYNAMICS: rmse_dyn},
        difference,
        se,
        people,
        n_reports,
        held.folds,
        why + scores,
        weight_choice,
        {PAPER: lpd_paper, DYNAMICS: lpd_dyn},
        lpd_difference,
        lpd_se,
        held.paper_report_sd,
    )


__all__ = [
    "MODEL_FOLDS",
    "REPORT_SD_BOUNDS",
    "HeldOutScores",
    "ModelChoice",
    "choose_model",
    "decide",
    "dynamics_predictions",
    "fit_report_sd",
    "held_out_scores",
    "paper_posteriors",
    "paper_predictions",
    "paper_report_log_predictive",
    "squared_errors",
]
