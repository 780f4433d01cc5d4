"""The risk set of `sartrust infer` and `run_filter`: a robot without events keeps its likelihood."""

import csv
import json

import numpy as np
import pytest

from app.cli import main
from app.trust.design import TrialLog, build_design, risk_set
from app.trust.events import RelationalEvent
from app.trust.fit import fit_brem
from app.trust.grounding import fit_trials
from app.trust.offline import run_filter
from app.trust.risk import GRID

from .conftest import THETA, write_events, write_trials, write_trust

E = RelationalEvent


@pytest.fixture
def silent_r2():
    """Two trials in which the human speaks to R1 only: R2 never appears in the events."""
    return [
        TrialLog(
            "1",
            0.0,
            40.0,
            (
                E(3.0, "H", "R1", "inquire"),
                E(4.0, "R1", "H", "report"),
                E(21.0, "H", "R1", "instruct"),
            ),
        ),
        TrialLog("2", 0.0, 25.0, (E(12.0, "H", "R1", "instruct"),)),
    ]


def _theta_file(tmp_path):
    path = tmp_path / "theta.json"
    names = ("baseline_inquire", "baseline_instruct", "inertia", "reciprocity", "command", "trust")
    path.write_text(json.dumps(dict(zip(names, THETA.tolist(), strict=True))))
    return str(path)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _infer(tmp_path, trials, *extra):
    events, spans, out = tmp_path / "events.csv", tmp_path / "trials.csv", tmp_path / "post.csv"
    write_events(events, trials)
    write_trials(spans, trials)
    argv = ["infer", str(events), "--trials", str(spans), "--theta", _theta_file(tmp_path)]
    return main([*argv, *extra, "--out", str(out)]), out


def test_infer_keeps_a_robot_without_events(tmp_path, silent_r2):
    code, out = _infer(tmp_path, silent_r2)
    assert code == 0
    rows = _rows(out)
    assert {r["robot"] for r in rows} == {"R1", "R2"}  # before: R2 was silently dropped
    expected = list(run_filter(silent_r2, THETA, robots=("R1", "R2")))
    assert len(rows) == len(expected)
    for row, res in zip(rows, expected, strict=True):
        assert (row["robot"], float(row["time"])) == (res.robot, res.end)
        assert [float(row[f"p{k}"]) for k in range(11)] == res.posterior.tolist()
    # silence is evidence: with a negative trust coefficient, no commands means high trust
    r2 = [r for r in expected if r.robot == "R2"]
    assert r2[0].trust_mean > 0.5 and not np.allclose(r2[0].posterior, 1 / len(GRID))
    # and R1's posterior does not depend on R2 being in the risk set (a robot's own dyads)
    alone = [r for r in run_filter(silent_r2, THETA, robots=("R1",))]
    np.testing.assert_allclose(
        [r.posterior for r in alone], [r.posterior for r in expected if r.robot == "R1"], rtol=1e-12
    )


def test_infer_robots_option_and_trust_file_default(tmp_path, silent_r2):
    code, out = _infer(tmp_path, silent_r2, "--robots", "R1,R2,R3")
    assert code == 0 and {r["robot"] for r in _rows(out)} == {"R1", "R2", "R3"}
    trust = tmp_path / "trust.csv"
    write_trust(
        trust, {"1": {"R1": 0.6, "R2": 0.4, "R9": 0.5}, "2": {"R1": 0.6, "R2": 0.4, "R9": 0.5}}
    )
    code, out = _infer(tmp_path, silent_r2, "--trust", str(trust), "--prior", "reported")
    assert code == 0 and {r["robot"] for r in _rows(out)} == {"R1", "R2", "R9"}
    code, out = _infer(tmp_path, silent_r2, "--trust", str(trust))  # uniform prior, same set
    assert code == 0 and {r["robot"] for r in _rows(out)} == {"R1", "R2", "R9"}


@pytest.mark.parametrize(
    ("robots", "problem"),
    [
        ("R2", "the events name robot(s) R1 that are not in the risk set"),
        ("R1,R1", "robots named twice"),
        ("R1,,R2", "an empty robot name"),
        ("R1,H", "'H' is the human"),
    ],
)
def test_infer_refuses_a_bad_robots_list(tmp_path, silent_r2, capsys, robots, problem):
    code, out = _infer(tmp_path, silent_r2, "--robots", robots)
    err = capsys.readouterr().err
    assert code == 2 and problem in err and err.count("\n") == 1
    assert not out.exists()


def test_python_api_defaults_to_the_risk_set(silent_r2):
    assert risk_set(silent_r2) == ("R1", "R2")
    other = [TrialLog("x", 0.0, 10.0, (E(1.0, "H", "A", "inquire"),))]
    assert risk_set(other) == ("A",)
    assert risk_set(other, named=("B",)) == ("A", "B")
    default = list(run_filter(silent_r2, THETA))
    explicit = list(run_filter(silent_r2, THETA, robots=("R1", "R2")))
    assert [r.robot for r in default] == [r.robot for r in explicit]
    for a, b in zip(default, explicit, strict=True):
        np.testing.assert_array_equal(a.posterior, b.posterior)
    g0 = {"1": {"R1": 0.5, "R3": 0.2}, "2": {"R1": 0.5, "R3": 0.2}}
    robots = {r.robot for r in run_filter(silent_r2, THETA, g0=g0, prior="reported")}
    assert robots == {"R1", "R3"}  # the robots given trust, not the SPEC team


def test_fit_trials_takes_the_robots_given_trust(practice):
    trials, trust = practice
    extended = {t: {**g, "R3": 0.5} for t, g in trust.items()}
    expected = fit_brem(build_design(trials, extended, robots=("R1", "R2", "R3")))
    assert fit_trials(trials, extended).loglik == expected.loglik
