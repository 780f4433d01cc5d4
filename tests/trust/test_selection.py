"""`recommended`: the model a pilot's held-out reports support (app.trust.selection)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.trust.dynamics_fit import PersonData
from app.trust.registry import DYNAMICS, PAPER
from app.trust.selection import choose_model, squared_errors


def _pilot(generator: str, n: int, seed: int = 0, duration: float = 150.0) -> list[PersonData]:
    """A seeded pilot of `n` practice trials at about 12 commands (app.validity.generators):
    each trial one person, the report after it."""
    from app.validity.generators import calibrate_tempo, practice_trials

    rng = np.random.default_rng(seed)
    tempo = calibrate_tempo(generator, 12, rng, duration=150.0)
    logs, reported = practice_trials(generator, n, rng, tempo=tempo, duration=duration)
    return [PersonData(log.trial, [log], [reported[log.trial]]) for log in logs]


@pytest.mark.slow
def test_data_of_the_papers_brem_choose_the_papers_model():
    # trust moves only by the paper's drift and the commands carry it: the paper's filter
    # predicts the held-out reports better, so the larger model is not chosen
    choice = choose_model(_pilot("brem", 24), max_iter=10, weights=(1.0,))
    assert choice.model == PAPER, choice.reason
    assert choice.rmse[PAPER] < choice.rmse[DYNAMICS]
    assert choice.difference < 0
    # the log predictive is reported beside it and agrees here
    assert choice.log_predictive[PAPER] > choice.log_predictive[DYNAMICS]
    assert choice.log_predictive_difference == pytest.approx(
        (choice.log_predictive[DYNAMICS] - choice.log_predictive[PAPER]) / 24, abs=1e-9
    )
    assert "does not predict the held-out reports with less error" in choice.reason
    assert f"{choice.rmse[PAPER]:.4f}" in choice.reason
    assert f"{choice.log_predictive[PAPER]:.2f}" in choice.reason
    d = choice.to_dict()
    assert d["model"] == PAPER and d["score"] == "held-out report RMSE"
    assert d["reports"] == 48 and d["people"] == 24 and d["folds"] == 5
    assert len(d["paper_report_sd"]) == 5
    assert d["command_weight_choice"]["command_weight"] == 1.0


@pytest.mark.slow
def test_experience_driven_data_choose_trust_dynamics():
    # trust is a Beta-experience model of what the view shows (the hawkes generator): the
    # paper's filter, which reads trust only from the commands, predicts the reports worse
    choice = choose_model(_pilot("hawkes", 24), max_iter=10, weights=(0.3,))
    assert choice.model == DYNAMICS, choice.reason
    assert choice.difference > choice.se > 0
    assert choice.rmse[DYNAMICS] < choice.rmse[PAPER] - 0.03
    assert choice.log_predictive_difference > 0
    assert "predicts the held-out reports with less error" in choice.reason
    assert choice.command_weight == 0.3
    assert choice.folds == 5  # the weight's two folds, then five for the choice


@pytest.mark.slow
def test_the_choice_on_the_weight_choices_folds_uses_its_fits():
    """With model_folds equal to the weight choice's folds the fold fits are not repeated:
    trust-dynamics' held-out log predictive is the weight choice's own held-out score."""
    from app.trust.dynamics_fit import choose_command_weight

    people = _pilot("hawkes", 12, seed=5, duration=60.0)
    wc = choose_command_weight(people, weights=(1.0,), max_iter=5)
    choice = choose_model(people, weight_choice=wc, model_folds=2)
    assert choice.folds == 2
    assert choice.log_predictive[DYNAMICS] == pytest.approx(wc.scores[1.0], abs=1e-9)
    five = choose_model(people, weight_choice=wc, model_folds=5, max_iter=5)
    assert five.folds == 5 and len(five.paper_report_sd) == 5
    assert five.log_predictive[DYNAMICS] != pytest.approx(wc.scores[1.0], abs=1e-6)


def test_the_choice_follows_the_sign_of_the_squared_error_difference():
    """decide: trust-dynamics exactly when its held-out squared error, averaged per person, is
    lower — by any margin, whatever the log predictive says; the differences are per person,
    their se over the people."""
    from app.trust.dynamics import DynamicsParams
    from app.trust.dynamics_fit import DynamicsFit, WeightChoice
    from app.trust.selection import HeldOutScores, decide

    fit = DynamicsFit(DynamicsParams(), {}, {}, {}, {}, {}, 0.0, 0.0, True, 0, 3, 0)
    wc = WeightChoice(1.0, {1.0: 0.0}, 2, fit, {})
    dyn_sq = [[0.01, 0.04], [0.09, 0.0], [0.0, 0.01]]
    lpd_dyn, lpd_paper = [-1.0, -2.0, -0.5], [-1.2, -2.1, -0.1]
    for paper_sq, want in (
        ([[0.01, 0.04], [0.09, 0.0], [0.0, 0.011]], DYNAMICS),  # the paper's 0.0005 worse
        ([[0.01, 0.04], [0.09, 0.0], [0.0, 0.009]], PAPER),  # the paper's 0.0005 better
        (dyn_sq, PAPER),  # a tie: the paper's
    ):
        held = HeldOutScores(
            {DYNAMICS: lpd_dyn, PAPER: lpd_paper},
            {DYNAMICS: dyn_sq, PAPER: paper_sq},
            (0.1, 0.2),
            2,
            "",
        )
        choice = decide(held, wc)
        diffs = np.mean(paper_sq, axis=1) - np.mean(dyn_sq, axis=1)
        assert choice.model == want
        assert choice.difference == pytest.approx(diffs.mean(), abs=1e-15)
        assert choice.se == pytest.approx(diffs.std(ddof=1) / math.sqrt(3), abs=1e-15)
        assert choice.rmse[PAPER] == pytest.approx(math.sqrt(np.mean(paper_sq)), abs=1e-15)
        lpd = np.subtract(lpd_dyn, lpd_paper)
        assert choice.log_predictive == pytest.approx({DYNAMICS: -3.5, PAPER: -3.4})
        assert choice.log_predictive_difference == pytest.approx(lpd.mean(), abs=1e-15)
        assert choice.log_predictive_se == pytest.approx(lpd.std(ddof=1) / math.sqrt(3))
        assert choice.to_dict()["paper_report_sd"] == [0.1, 0.2]
    failed = HeldOutScores(
        {DYNAMICS: [-1.0, -1.0, -1.0], PAPER: [math.nan] * 3},
        {DYNAMICS: dyn_sq, PAPER: [[], [], []]},
        (),
        2,
        "the paper's model could not be fitted on fold 1: x",
    )
    choice = decide(failed, wc)
    assert choice.model == DYNAMICS and choice.reason == failed.failed
    assert choice.to_dict()["held_out_report_rmse"][PAPER] is None


def test_squared_errors_pair_each_report_with_its_prediction():
    from app.trust.design import TrialLog

    log = TrialLog("a", 0.0, 10.0, ())
    person = PersonData("p", [log, log], [{"R1": 0.8, "R2": 0.4}, None])
    errors = squared_errors(person, [{"R1": 0.5, "R2": 0.5}, {"R1": 0.1, "R2": 0.1}])
    assert errors == pytest.approx([0.09, 0.01])  # the second trial has no report
    assert squared_errors(person, [None, None]) == []


@pytest.mark.slow
def test_fit_and_infer_with_model_recommended(tmp_path, capsys):
    """`fit --model recommended` writes the chosen model's fit with its model_choice; `infer
    --model recommended` runs the model that file names."""
    import csv
    import json

    from app.cli import main
    from app.trust.io import write_logs, write_outcomes

    people = _pilot("hawkes", 4, seed=3, duration=30.0)
    logs = [p.trials[0] for p in people]
    write_logs(tmp_path, logs, {p.pid: dict(p.reports[0]) for p in people})
    write_outcomes(tmp_path / "outcomes.csv", logs)
    files = [
        str(tmp_path / "events.csv"),
        "--trials",
        str(tmp_path / "trials.csv"),
        "--trust",
        str(tmp_path / "trust.csv"),
    ]
    outcomes = ["--outcomes", str(tmp_path / "outcomes.csv")]
    code = main(["fit", *files, *outcomes, "--model", "recommended"])
    out, err = capsys.readouterr()
    assert code == 0, err
    fit = json.loads(out)
    choice = fit["model_choice"]
    assert fit["model"] == choice["model"] in (PAPER, DYNAMICS)
    assert choice["reason"] and f"recommended: {choice['model']}" in err
    rmse = choice["held_out_report_rmse"]
    assert set(rmse) == {PAPER, DYNAMICS} and all(v is None or v > 0 for v in rmse.values())
    (tmp_path / "fit.json").write_text(out)
    infer = ["infer", *files, "--theta", str(tmp_path / "fit.json"), "--prior", "reported"]
    assert main([*infer, "--model", "recommended", *outcomes]) == (
        0 if choice["model"] == DYNAMICS else 2  # the paper's model reads no outcomes
    )
    capsys.readouterr()
    assert main([*infer, "--model", "recommended"]) == 0
    rows = list(csv.DictReader(capsys.readouterr().out.splitlines()))
    assert rows and all(0.0 <= float(r["trust_mean"]) <= 1.0 for r in rows)
    # the same as naming the chosen model
    assert main([*infer, "--model", choice["model"]]) == 0
    named = list(csv.DictReader(capsys.readouterr().out.splitlines()))
    assert [r["trust_mean"] for r in named] == [r["trust_mean"] for r in rows]
    assert not any(math.isnan(float(r["trust_mean"])) for r in rows)


def _direct_log_predictive(posterior, y, sd):
    """log Σ_i p_i P(y's bin | g_i): the bin ±0.05 around y, open at the scale's ends, from
    scipy's normal law."""
    from scipy.stats import norm

    grid = np.arange(11) / 10.0
    lo = -np.inf if y - 0.05 <= 0.0 else y - 0.05
    hi = np.inf if y + 0.05 >= 1.0 else y + 0.05
    return math.log(
        sum(
            p * (norm.cdf(hi, g, sd) - norm.cdf(lo, g, sd))
            for p, g in zip(posterior, grid, strict=True)
        )
    )


def test_papers_report_log_predictive_is_the_bins_probability_under_its_posterior():
    from app.trust.design import TrialLog
    from app.trust.selection import paper_report_log_predictive

    rng = np.random.default_rng(4)
    post = [
        {"R1": rng.dirichlet(np.ones(11)), "R2": rng.dirichlet(np.ones(11))},
        None,  # no window: its report is not scored
        {"R1": rng.dirichlet(np.ones(11)), "R2": rng.dirichlet(np.ones(11))},
    ]
    log = TrialLog("a", 0.0, 10.0, ())
    reports = [{"R1": 0.7, "R2": 0.0}, {"R1": 0.5, "R2": 0.5}, {"R1": 1.0, "R2": 0.3}]
    person = PersonData("p", [log, log, log], reports)
    for sd in (0.03, 0.12, 0.4):
        want = sum(
            _direct_log_predictive(post[k][r], reports[k][r], sd)
            for k in (0, 2)
            for r in ("R1", "R2")
        )
        assert paper_report_log_predictive(person, post, sd) == pytest.approx(want, abs=1e-12)
    # a report without a prediction (no window) and a trial without a report add nothing
    assert paper_report_log_predictive(PersonData("q", [log], [None]), post[:1], 0.1) == 0.0


def test_the_papers_report_sd_maximises_the_training_log_predictive():
    from app.trust.design import TrialLog
    from app.trust.selection import REPORT_SD_BOUNDS, fit_report_sd, paper_report_log_predictive

    rng = np.random.default_rng(7)
    log = TrialLog("a", 0.0, 10.0, ())
    people, posts = [], []
    for i in range(30):
        g = rng.uniform(0.2, 0.8)
        # a posterior about g (sd 0.1), the reports g + N(0, 0.15²) on the 0-10 scale
        q = np.exp(-0.5 * ((np.arange(11) / 10.0 - g) / 0.1) ** 2)
        posts.append([{"R1": q / q.sum()}])
        y = float(np.clip(np.round((g + rng.normal(0, 0.15)) * 10) / 10, 0, 1))
        people.append(PersonData(f"p{i}", [log], [{"R1": y}]))
    sd = fit_report_sd(people, posts)

    def total(s):
        return sum(paper_report_log_predictive(p, q, s) for p, q in zip(people, posts, strict=True))

    grid = np.exp(np.linspace(*np.log(REPORT_SD_BOUNDS), 4001))  # brute force over the range
    best = grid[int(np.argmax([total(s) for s in grid]))]
    assert sd == pytest.approx(best, rel=2e-3)
    assert total(sd) >= max(total(s) for s in grid) - 1e-6
    assert 0.05 < sd < 0.25  # the spread the reports have beyond the posterior's


def test_paper_predictions_are_the_means_of_its_posteriors():
    from app.trust.grounding import fit_trials
    from app.trust.risk import GRID
    from app.trust.selection import paper_posteriors, paper_predictions
    from app.trust.settings import FilterSettings

    people = _pilot("brem", 6, seed=2, duration=60.0)
    logs = [p.trials[0] for p in people]
    reported = {p.pid: dict(p.reports[0]) for p in people}
    theta = fit_trials(logs, reported).params()
    g0 = {"R1": 0.6, "R2": 0.4}
    settings = FilterSettings()
    posts = paper_posteriors(theta, people, ("R1", "R2"), settings, g0)
    means = paper_predictions(theta, people, ("R1", "R2"), settings, g0)
    for post, mean in zip(posts, means, strict=True):
        assert post[0] is not None and mean[0] is not None
        for r in ("R1", "R2"):
            assert post[0][r].sum() == pytest.approx(1.0, abs=1e-12)
            assert mean[0][r] == pytest.approx(float(GRID @ post[0][r]), abs=1e-15)
