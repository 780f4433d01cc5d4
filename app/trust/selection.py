"""Which trust model a pilot supports (``recommended``): the paper's or trust-dynamics, chosen
by how well each predicts the pilot's reports when they are held out.

The only measurement of trust a lab has is what people report, so the choice is made on the
reports and nothing else (never on a latent trust). The pilot's people are split into
`folds` folds (every `folds`-th person, as ``choose_command_weight`` splits them); on each
fold, each model is fitted on the other folds' people and predicts the fold's reports from
their events alone:

- ``li-zhang-2024`` (docs/model.md §1-9): theta by the paper's fit of the training trials
  (app.trust.grounding.fit_trials), then its filter over the held-out person's trials (carried
  over between them), from the reported prior centred on the report before the first trial if
  there is one, else on the training reports' mean; the prediction of a report after a trial
  is the posterior mean at the trial's end;
- ``trust-dynamics`` (docs/model.md §10): at the command weight chosen by its own
  cross-validation (app.trust.dynamics_fit.choose_command_weight, on the same folds), the
  parameters fitted on the training folds at that weight, its filter over the held-out
  person's trials without their reports; the prediction is again the posterior mean at the
  trial's end.

The score is the held-out **report RMSE** of each model. The paired difference of squared
errors is averaged per person; trust-dynamics, the larger model, is chosen only if it predicts
better than the paper's by more than one standard error of that difference over the people
(the one-standard-error rule: a tie, or a difference the pilot cannot tell from noise, goes to
the simpler model). If the paper's model cannot be fitted on a fold (app.trust.errors), it is
not a candidate and trust-dynamics is chosen, with the reason.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from app.constants import ROBOTS
from app.trust.design import TrialLog
from app.trust.dynamics_fit import (
    COMMAND_WEIGHTS,
    PersonData,
    WeightChoice,
    choose_command_weight,
    run_trial,
)
from app.trust.errors import TrustModelError
from app.trust.events import HUMAN
from app.trust.offline import window_bounds
from app.trust.registry import DYNAMICS, PAPER
from app.trust.settings import FilterSettings

if TYPE_CHECKING:
    from app.trust.dynamics import DynamicsParams

#: one person's predictions: per trial, the predicted report per robot (None: no report to predict)
Predictions = list[dict[str, float] | None]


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

    @property
    def command_weight(self) -> float:
        return self.weight_choice.weight

    def to_dict(self) -> dict[str, object]:
        return {
            "model": self.model,
            "score": "held-out report RMSE",
            "held_out_report_rmse": {
                k: (None if math.isnan(v) else v) for k, v in self.rmse.items()
            },
            "squared_error_difference": None if math.isnan(self.difference) else self.difference,
            "squared_error_difference_se": None if math.isnan(self.se) else self.se,
            "people": self.people,
            "reports": self.reports,
            "folds": self.folds,
            "reason": self.reason,
            "command_weight_choice": self.weight_choice.to_dict(),
        }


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
    from app.trust.filter import TrustFilter

    out: list[Predictions] = []
    for p in people:
        filt = TrustFilter(
            dict(theta),
            robots,
            human=human,
            memory=settings.memory,
            drift=settings.drift,
            prior=settings.prior,
            risk=settings.risk,
            carry_over=True,
            prior_sd=settings.prior_sd,
            model=settings.model(),
            drift_model=settings.drift_model,
            drift_sd=settings.drift_sd,
            probe_sd=settings.probe_sd,
        )
        mine: Predictions = []
        for k, trial in enumerate(p.trials):
            start = dict(p.initial) if (k == 0 and p.initial) else dict(g0)
            filt.start_trial(trial.trial, trial.start, {r: start[r] for r in robots})
            events, i = trial.events, 0
            last: dict[str, float] = {}
            for t_k in window_bounds(trial.start, trial.end, settings.window):
                while i < len(events) and events[i].time <= t_k:
                    filt.add(events[i])
                    i += 1
                for r in filt.end_window(t_k):
                    last[r.robot] = float(r.trust_mean)
            filt.end_trial(trial.end)
            mine.append(last or None)
        out.append(mine)
    return out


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
        for k, trial in enumerate(p.trials):
            filt.start_trial(trial.trial, trial.start, p.initial if k == 0 else None)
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
) -> ModelChoice:
    """The model the pilot's held-out reports support (see the module docstring). `settings`
    are the paper's filter's (window, memory, drift, prior; default the protocol defaults);
    `weight_choice`, if given, is trust-dynamics' command-weight choice on the same people and
    folds (with its fold fits) and is not repeated."""
    from app.trust.grounding import fit_trials

    if not people:
        raise ValueError("no people to choose a model on")
    settings = settings or FilterSettings()
    robots = tuple(robots)
    window, memory = settings.window, settings.memory
    if weight_choice is None:
        weight_choice = choose_command_weight(
            people,
            robots,
            weights=weights,
            folds=folds,
            refit=refit,
            window=window,
            memory=memory,
            human=human,
            max_iter=max_iter,
            free_names=free_names,
        )
    folds = weight_choice.folds
    fold_params = weight_choice.fold_params.get(weight_choice.weight, ())
    if len(fold_params) != folds:
        raise ValueError("the command-weight choice holds no fold fits at its weight")
    err_paper: list[list[float]] = [[] for _ in people]
    err_dyn: list[list[float]] = [[] for _ in people]
    failed = ""
    for k in range(folds):
        train = [p for i, p in enumerate(people) if i % folds != k]
        test_idx = [i for i in range(len(people)) if i % folds == k]
        test = [people[i] for i in test_idx]
        dyn = dynamics_predictions(
            fold_params[k], test, robots, window=window, memory=memory, human=human
        )
        for i, pred in zip(test_idx, dyn, strict=True):
            err_dyn[i] = squared_errors(people[i], pred)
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
        paper = paper_predictions(theta, test, robots, settings, g0, human)
        for i, pred in zip(test_idx, paper, strict=True):
            err_paper[i] = squared_errors(people[i], pred)
    n_reports = sum(len(e) for e in err_dyn)
    if n_reports == 0:
        raise ValueError("no held-out report to score the models on")
    rmse_dyn = math.sqrt(sum(map(sum, err_dyn)) / n_reports)
    if failed:
        return ModelChoice(
            DYNAMICS,
            {PAPER: math.nan, DYNAMICS: rmse_dyn},
            math.nan,
            math.nan,
            len(people),
            n_reports,
            folds,
            failed,
            weight_choice,
        )
    rmse_paper = math.sqrt(sum(map(sum, err_paper)) / n_reports)
    diffs = np.array(
        [
            np.mean(np.asarray(a) - np.asarray(b))
            for a, b in zip(err_paper, err_dyn, strict=True)
            if a and len(a) == len(b)
        ]
    )
    difference = float(diffs.mean())
    se = float(diffs.std(ddof=1) / math.sqrt(len(diffs))) if len(diffs) > 1 else math.inf
    scores = (
        f"held-out report RMSE {rmse_paper:.4f} ({PAPER}) vs {rmse_dyn:.4f} ({DYNAMICS} at "
        f"command weight {weight_choice.weight:g}); squared-error difference "
        f"{difference:+.4f} ± {se:.4f} (se over {len(diffs)} people)"
    )
    if difference > se:
        model, why = DYNAMICS, f"{DYNAMICS} predicts the reports better by more than one se: "
    else:
        model, why = PAPER, f"{DYNAMICS} is not better by more than one se (the simpler model): "
    return ModelChoice(
        model,
        {PAPER: rmse_paper, DYNAMICS: rmse_dyn},
        difference,
        se,
        len(people),
        n_reports,
        folds,
        why + scores,
        weight_choice,
    )


__all__ = [
    "ModelChoice",
    "choose_model",
    "dynamics_predictions",
    "paper_predictions",
    "squared_errors",
]
