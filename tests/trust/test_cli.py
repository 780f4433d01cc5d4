"""`sartrust fit` / `sartrust infer` and the SPEC §6 readers, including bad files."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.trust.design import TrialLog, build_design
from app.trust.fit import fit_brem
from app.trust.offline import run_filter

from .conftest import write_events, write_trials, write_trust

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def files(tmp_path, practice):
    trials, trust = practice
    paths = {
        "events": tmp_path / "events.csv",
        "trials": tmp_path / "trials.csv",
        "trust": tmp_path / "trust.csv",
    }
    write_events(paths["events"], trials)
    write_trials(paths["trials"], trials)
    write_trust(paths["trust"], trust)
    return {k: str(v) for k, v in paths.items()}


def run_cli(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_fit_prints_the_json_of_the_api(files, practice, capsys):
    trials, trust = practice
    code, out, err = run_cli(
        ["fit", files["events"], "--trials", files["trials"], "--trust", files["trust"]], capsys
    )
    assert code == 0, err
    data = json.loads(out)
    expected = fit_brem(build_design(trials, trust)).to_dict()
    assert list(data) == ["theta", "se", "loglik", "converged", "iterations", "events"]
    for key in ("theta", "se"):
        np.testing.assert_allclose(
            list(data[key].values()), list(expected[key].values()), rtol=1e-12
        )
    assert data["loglik"] == pytest.approx(expected["loglik"], rel=1e-12)
    assert data["converged"] is True and data["events"] == expected["events"]


def test_fit_without_trials_spans_first_to_last_event(files, practice, capsys):
    trials, trust = practice
    code, out, _ = run_cli(["fit", files["events"], "--trust", files["trust"]], capsys)
    assert code == 0
    spans = [TrialLog(t.trial, t.events[0].time, t.events[-1].time, t.events) for t in trials]
    expected = fit_brem(build_design(spans, trust))
    assert json.loads(out)["loglik"] == pytest.approx(expected.loglik, rel=1e-12)


def test_fit_with_ridge_prior(files, tmp_path, capsys):
    pop = tmp_path / "pop.json"
    code, out, _ = run_cli(
        ["fit", files["events"], "--trials", files["trials"], "--trust", files["trust"]], capsys
    )
    pop.write_text(out)  # fit's own output is a valid theta file
    code, out2, err = run_cli(
        [
            "fit",
            files["events"],
            "--trials",
            files["trials"],
            "--trust",
            files["trust"],
            "--ridge",
            "5",
            "--theta-pop",
            str(pop),
        ],
        capsys,
    )
    assert code == 0, err
    a, b = json.loads(out), json.loads(out2)
    np.testing.assert_allclose(list(b["theta"].values()), list(a["theta"].values()), atol=1e-8)
    assert all(b["se"][k] < a["se"][k] for k in a["se"])


def test_equal_trust_exits_with_trust_not_identifiable(files, tmp_path, capsys):
    trust = tmp_path / "equal.csv"
    write_trust(trust, {"R1": 0.6, "R2": 0.6}, per_trial=False)
    code, out, err = run_cli(["fit", files["events"], "--trust", str(trust)], capsys)
    assert code == 3 and out == ""
    assert "trust not identifiable" in err and err.count("\n") == 1


def test_infer_writes_one_row_per_window_end_per_robot(files, practice, tmp_path, capsys):
    trials, trust = practice
    theta = tmp_path / "theta.json"
    _, out, _ = run_cli(
        ["fit", files["events"], "--trials", files["trials"], "--trust", files["trust"]], capsys
    )
    theta.write_text(out)
    dest = tmp_path / "post.csv"
    code, _, err = run_cli(
        [
            "infer",
            files["events"],
            "--trials",
            files["trials"],
            "--theta",
            str(theta),
            "--prior",
            "reported",
            "--trust",
            files["trust"],
            "--risk",
            "cvar:0.3",
            "--carry-over",
            "--out",
            str(dest),
        ],
        capsys,
    )
    assert code == 0, err
    with open(dest) as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["trial", "time", "robot", "trust_level", "trust_mean"] + [
        f"p{k}" for k in range(11)
    ]
    assert len(rows) == 8 * 30 * 2
    expected = list(
        run_filter(
            trials,
            json.loads(out)["theta"],
            window=10.0,
            prior="reported",
            g0=trust,
            risk="cvar:0.3",
            carry_over=True,
        )
    )
    for row, r in zip(rows, expected, strict=True):
        assert (row["trial"], float(row["time"]), row["robot"]) == (r.trial, r.end, r.robot)
        assert float(row["trust_level"]) == r.trust_level
        np.testing.assert_array_equal([float(row[f"p{k}"]) for k in range(11)], r.posterior)
    # stdout when no --out
    code, out, _ = run_cli(
        [
            "infer",
            files["events"],
            "--trials",
            files["trials"],
            "--theta",
            str(theta),
            "--window",
            "30",
        ],
        capsys,
    )
    assert code == 0 and out.count("\n") == 1 + 8 * 10 * 2


EVENTS_HEADER = "trial,time,sender,receiver,type\n"


@pytest.mark.parametrize(
    ("name", "content", "where", "problem"),
    [
        (
            "events.csv",
            "trial,time,sender,type\n1,0.5,H,inquire\n",
            "line 1",
            "missing column(s) receiver",
        ),
        (
            "events.csv",
            EVENTS_HEADER + "1,0.5,H,R1,inquire\n1,abc,H,R1,inquire\n",
            "line 3",
            "not a number",
        ),
        (
            "events.csv",
            EVENTS_HEADER + "1,2.0,H,R1,inquire\n1,1.0,H,R2,inquire\n",
            "line 3",
            "must not decrease",
        ),
        ("events.csv", EVENTS_HEADER + "1,2.0,H,R1,wave\n", "line 2", "unknown type 'wave'"),
        (
            "events.csv",
            EVENTS_HEADER + "1,2.0,R1,H,inquire\n",
            "line 2",
            "must be sent by the human",
        ),
        ("events.csv", EVENTS_HEADER + "1,nan,H,R1,inquire\n", "line 2", "not finite"),
        ("events.csv", EVENTS_HEADER + "9,2.0,H,R1,inquire\n", "line 2", "trial 9 is not in"),
        (
            "events.csv",
            EVENTS_HEADER + "1,500.0,H,R1,inquire\n",
            "line 2",
            "outside trial 1's span",
        ),
        ("trust.csv", "receiver,trust\nR1,0.4\nR2,7\n", "line 3", "outside [0, 1]"),
        ("trust.csv", "receiver,trust\nR1,0.4\n", "trust.csv", "no trust for robot(s) R2"),
        ("trials.csv", "trial,start,end\n1,10,5\n", "line 2", "before start"),
    ],
)
def test_bad_files_exit_non_zero_with_one_line(tmp_path, capsys, name, content, where, problem):
    good = {
        "events.csv": EVENTS_HEADER
        + "1,1.0,H,R1,inquire\n1,2.0,R1,H,report\n1,3.0,H,R2,instruct\n",
        "trials.csv": "trial,start,end\n1,0,100\n",
        "trust.csv": "receiver,trust\nR1,0.4\nR2,0.7\n",
    }
    good[name] = content
    for f, text in good.items():
        (tmp_path / f).write_text(text)
    code, out, err = run_cli(
        [
            "fit",
            str(tmp_path / "events.csv"),
            "--trials",
            str(tmp_path / "trials.csv"),
            "--trust",
            str(tmp_path / "trust.csv"),
        ],
        capsys,
    )
    assert code == 2 and out == ""
    assert err.count("\n") == 1, err
    assert name in err and where in err and problem in err, err


def test_human_id_option(tmp_path, capsys):
    (tmp_path / "e.csv").write_text(
        EVENTS_HEADER + "1,1.0,P,A,inquire\n1,2.0,A,P,report\n1,3.0,P,B,instruct\n"
    )
    (tmp_path / "t.csv").write_text("receiver,trust\nA,0.4\nB,0.7\n")
    code, _, err = run_cli(
        ["fit", str(tmp_path / "e.csv"), "--trust", str(tmp_path / "t.csv")], capsys
    )
    assert code == 2 and "must be sent by the human 'H'" in err
    code, _, err = run_cli(
        ["fit", str(tmp_path / "e.csv"), "--trust", str(tmp_path / "t.csv"), "--human", "P"], capsys
    )
    assert code != 2 and "human" not in err  # read fine; too few events to estimate


def test_cli_module_starts_without_heavy_imports_and_runs_as_a_process(files):
    probe = "import sys, app.cli, app.trust.cli; print(sorted(m for m in ('numpy', 'statsmodels', 'scipy', 'pandas') if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "[]"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "app.cli",
            "fit",
            files["events"],
            "--trust",
            files["trust"],
            "--memory",
            "0",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "memory" in proc.stderr


def test_non_convergence_prints_the_json_and_exits_4(files, capsys):
    code, out, err = run_cli(
        [
            "fit",
            files["events"],
            "--trials",
            files["trials"],
            "--trust",
            files["trust"],
            "--max-iter",
            "1",
        ],
        capsys,
    )
    assert code == 4 and json.loads(out)["converged"] is False
    assert "did not converge" in err and err.count("\n") == 1


def test_robot_named_only_in_the_trust_file_joins_the_risk_set(files, practice, tmp_path, capsys):
    trials, trust = practice
    extended = {t: {**g, "R3": 0.5} for t, g in trust.items()}
    path = tmp_path / "trust3.csv"
    write_trust(path, extended)
    code, out, _ = run_cli(
        ["fit", files["events"], "--trials", files["trials"], "--trust", str(path)], capsys
    )
    assert code == 0
    expected = fit_brem(build_design(trials, extended, robots=("R1", "R2", "R3")))
    assert json.loads(out)["loglik"] == pytest.approx(expected.loglik, rel=1e-12)
