"""`sartrust power`: the share of simulated studies where each test is significant."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from app.simulation.power import markdown, power_table
from tests.simulation.test_simulate import SHORT

REPO = Path(__file__).resolve().parents[2]


def test_power_is_the_share_of_studies_below_alpha():
    def t(p, effect, measure="success_rate", test="paired t"):
        return {"measure": measure, "test": test, "a": "x", "b": "y", "n": 8, "p": p,
                "statistic": 1.0, "effect": effect}  # fmt: skip

    results = {
        8: [[t(0.01, 0.5)], [t(0.2, 0.1)], [t(0.04, -0.2)], [t(None, None)]],
        16: [[t(0.001, 0.6)], [t(0.03, 0.4)]],
    }
    rows = {(r["participants"]): r for r in power_table(results, alpha=0.05)}
    assert rows[8]["power"] == 2 / 4  # an untestable study counts as not significant
    assert rows[8]["tested"] == 3
    assert rows[8]["mean_effect"] == pytest.approx((0.5 + 0.1 - 0.2) / 3)
    assert rows[8]["same_sign"] == pytest.approx(2 / 3)
    assert rows[16]["power"] == 1.0 and rows[16]["mean_effect"] == pytest.approx(0.5)
    table = markdown(power_table(results))
    assert "| success_rate | paired t | 0.50 | 1.00 | +0.13 | +0.50 |" in table


@pytest.mark.slow
def test_sartrust_power_runs_studies_and_writes_table_and_plot(tmp_path):
    protocol = tmp_path / "short.yaml"
    protocol.write_text(SHORT)
    out = tmp_path / "power"
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "power", "--participants", "2,3", "--studies", "2",
         "--protocol", str(protocol), "--out", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=900, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "| success_rate | paired t |" in done.stdout
    meta = json.loads((out / "power.json").read_text())
    assert meta["sizes"] == [2, 3] and meta["studies"] == 2
    with open(out / "power.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    tests = {(r["measure"], r["test"]) for r in rows}
    assert {("success_rate", "paired t"), ("commands", "two-sample t")} <= tests
    assert ("preference", "binomial") in tests or any(m == "preference" for m, _ in tests)
    assert all(0.0 <= float(r["power"]) <= 1.0 for r in rows)
    assert (out / "power.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = subprocess.run(
        [sys.executable, "-m", "app.cli", "power", "--participants", "x", "--studies", "2"],
        cwd=REPO, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert bad.returncode == 2 and "sizes" in bad.stderr
