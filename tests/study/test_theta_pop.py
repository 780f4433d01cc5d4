"""The default protocol's theta_pop is exactly what its documented command regenerates."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from app.study.protocol import default_protocol
from app.study.theta_pop import fit_theta_pop
from app.trust.statistics import STATISTIC_NAMES

REPO = Path(__file__).resolve().parents[2]


def test_the_protocols_theta_pop_is_the_regeneration_commands_output():
    protocol = default_protocol()
    fit = fit_theta_pop(20, seed=1)
    assert fit["converged"]
    assert {n: round(fit["theta"][n], 3) for n in STATISTIC_NAMES} == protocol.trust.theta_pop
    assert "python -m app.study.theta_pop --participants 20 --seed 1" in " ".join(
        protocol.trust.theta_pop_source.split()
    )


@pytest.mark.slow
def test_the_command_writes_files_sartrust_fit_agrees_with(tmp_path):
    out = tmp_path / "practice"
    run = subprocess.run(
        [sys.executable, "-m", "app.study.theta_pop", "--participants", "6", "--seed", "2",
         "--out", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    printed = json.loads(run.stdout)
    fit = subprocess.run(
        [sys.executable, "-m", "app.cli", "fit", str(out / "events.csv"), "--trials",
         str(out / "trials.csv"), "--trust", str(out / "trust.csv")],
        cwd=REPO, capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    again = json.loads(fit.stdout)
    for name in STATISTIC_NAMES:
        assert again["theta"][name] == pytest.approx(printed["theta"][name], abs=1e-9)
