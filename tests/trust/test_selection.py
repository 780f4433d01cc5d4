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
    assert choice.difference <= choice.se
    assert "simpler model" in choice.reason and f"{choice.rmse[PAPER]:.4f}" in choice.reason
    d = choice.to_dict()
    assert d["model"] == PAPER and d["score"] == "held-out report RMSE"
    assert d["reports"] == 48 and d["people"] == 24 and d["folds"] == 2
    assert d["command_weight_choice"]["command_weight"] == 1.0


@pytest.mark.slow
def test_experience_driven_data_choose_trust_dynamics():
    # trust is a Beta-experience model of what the view shows (the hawkes generator): the
    # paper's filter, which reads trust only from the commands, predicts the reports worse
    choice = choose_model(_pilot("hawkes", 24), max_iter=10, weights=(0.3,))
    assert choice.model == DYNAMICS, choice.reason
    assert choice.difference > choice.se > 0
    assert choice.rmse[DYNAMICS] < choice.rmse[PAPER] - 0.03
    assert "better by more than one se" in choice.reason
    assert choice.command_weight == 0.3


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
