"""The extensions on the command line: fit --effects/--statistics, infer with their theta,
--drift-model, --probes; sartrust validate (a small run: the code path, and its errors)."""

import csv
import json

import numpy as np
import pytest

from app.cli import main
from app.trust.design import build_design
from app.trust.fit import fit_brem
from app.trust.model import ModelSpec
from app.trust.offline import run_filter

from .conftest import write_events, write_trials, write_trust


@pytest.fixture
def files(tmp_path, practice):
    trials, trust = practice
    paths = {k: tmp_path / f"{k}.csv" for k in ("events", "trials", "trust", "probes")}
    write_events(paths["events"], trials)
    write_trials(paths["trials"], trials)
    write_trust(paths["trust"], trust)
    write_trust(paths["probes"], {t: {"R1": 0.3, "R2": 0.8} for t in trust})
    return {k: str(v) for k, v in paths.items()}


def test_fit_and_infer_with_every_extension(files, practice, tmp_path, capsys):
    trials, trust = practice
    model = ModelSpec("type_specific", ("recency", "refusal"))
    code = main(
        [
            "fit",
            files["events"],
            "--trials",
            files["trials"],
            "--trust",
            files["trust"],
            "--effects",
            "type_specific",
            "--statistics",
            "refusal,recency",
        ]
    )
    out = capsys.readouterr().out
    assert code == 0
    fitted = json.loads(out)
    assert list(fitted["theta"]) == list(model.names)
    expected = fit_brem(build_design(trials, trust, model=model))
    np.testing.assert_allclose(list(fitted["theta"].values()), expected.theta, rtol=1e-12)
    theta = tmp_path / "theta.json"
    theta.write_text(out)
    dest = tmp_path / "post.csv"
    code = main(
        [
            "infer",
            files["events"],
            "--trials",
            files["trials"],
            "--theta",
            str(theta),
            "--carry-over",
            "--drift-model",
            "mixture",
            "--drift-sd",
            "0.1",
            "--probes",
            files["probes"],
            "--probe-sd",
            "0.2",
            "--out",
            str(dest),
        ]
    )
    assert code == 0
    with open(dest, newline="") as f:
        rows = list(csv.DictReader(f))
    res = list(
        run_filter(
            trials,
            fitted["theta"],
            carry_over=True,
            model=model,
            drift_model="mixture",
            drift_sd=0.1,
            probe_sd=0.2,
            probes={t: {"R1": 0.3, "R2": 0.8} for t in trust},
        )
    )
    assert [float(r["p3"]) for r in rows] == [float(r.posterior[3]) for r in res]


@pytest.mark.parametrize(
    ("argv", "problem"),
    [
        (["--statistics", "gossip"], "unknown statistic"),
        (["--drift-sd", "0"], "must be positive"),
    ],
)
def test_bad_extension_options_exit_2(files, tmp_path, capsys, argv, problem):
    theta = tmp_path / "theta.json"
    main(["fit", files["events"], "--trials", files["trials"], "--trust", files["trust"]])
    theta.write_text(capsys.readouterr().out)
    if argv[0] == "--statistics":
        cmd = [
            "fit",
            files["events"],
            "--trials",
            files["trials"],
            "--trust",
            files["trust"],
            *argv,
        ]
    else:
        cmd = [
            "infer",
            files["events"],
            "--trials",
            files["trials"],
            "--theta",
            str(theta),
            "--drift-model",
            "mixture",
            *argv,
        ]
    code = main(cmd)
    err = capsys.readouterr().err
    assert code == 2 and problem in err and err.count("\n") == 1


def test_validate_runs_small_and_refuses_bad_input(capsys):
    code = main(
        [
            "validate",
            "--generators",
            "brem",
            "--commands",
            "10",
            "--participants",
            "2",
            "--trials",
            "2",
            "--pilot",
            "6",
            "--effects",
            "type_specific",
            "--json",
        ]
    )
    out, err = capsys.readouterr()
    assert code == 0 and "[1/1] brem" in err
    data = json.loads(out)
    assert data["config"]["model"] == "li-zhang-2024 + type-specific trust"
    assert [r["method"] for r in data["rows"]] == [
        "yours",
        "li-zhang-2024",
        "constant",
        "constant 0.5",
        "population mean",
        "count regression",
        "beta",
        "limit (exact posterior)",  # brem's posterior with its true theta
    ]
    for argv, problem in (
        (["--generators", "nobody"], "unknown"),
        (["--commands", "x"], "not a list of numbers"),
        (["--participants", "1"], "at least 2"),
        (["--drift", "2"], "in [0, 1]"),
        (["--theta", "generator", "--generators", "renewal"], "only the brem and participants"),
        (["--theta", "generator", "--generators", "brem", "--model", "recommended"], "on a pilot"),
    ):
        assert main(["validate", *argv]) == 2
        assert problem in capsys.readouterr().err


def test_validate_with_the_generators_theta():
    import math

    from app.validity.generators import BREM_THETA, generator_theta

    theta = generator_theta("brem", 2.0)
    assert list(theta.values()) == [*(BREM_THETA[:2] + math.log(2.0)), *BREM_THETA[2:]]
    assert generator_theta("renewal", 1.0) is None
    assert (
        main(
            [
                "validate",
                "--generators",
                "brem",
                "--commands",
                "10",
                "--participants",
                "2",
                "--trials",
                "1",
                "--pilot",
                "4",
                "--theta",
                "generator",
            ]
        )
        == 0
    )


def test_validate_reads_its_switches_as_infer_does():
    """`--carry-over/--no-carry-over` and `--probe/--no-probe`, the spelling of `infer`."""
    from app.validity.cli import _config, build_parser

    parser = build_parser()

    def settings(*argv: str):
        return _config(parser.parse_args(["--generators", "brem", *argv])).settings

    default = settings()
    assert settings("--no-carry-over").carry_over is False
    assert settings("--carry-over").carry_over is True
    assert settings("--probe").probe_observation is True
    assert settings("--no-probe").probe_observation is False
    assert settings().carry_over == default.carry_over
    with pytest.raises(SystemExit):
        parser.parse_args(["--carry-over", "yes"])
