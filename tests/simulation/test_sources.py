"""`python -m app.simulation.sources`: the effect by trust source and start-up reveal."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from scipy import stats

from app.simulation import sources
from app.study.protocol import load_protocol

from .test_simulate import SHORT


def test_with_reveal_sets_the_protocol_choice_everywhere(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(SHORT)
    base = load_protocol(path)
    assert base.autonomy.reveal.startup is True
    quiet = sources.with_reveal(base, False)
    assert quiet.autonomy.reveal.startup is False
    assert quiet.model_dump(exclude={"autonomy"}) == base.model_dump(exclude={"autonomy"})
    ablation = load_protocol("ablation-2x2")
    own = [c for c in sources.with_reveal(ablation, False).main.conditions if c.autonomy]
    assert own and all(c.autonomy.reveal.startup is False for c in own)


def study(source, startup, a, b, p, dz):
    t = {"a": "baseline", "b": "trust_preserved", "mean_a": a, "mean_b": b, "p": p, "d_z": dz}
    return {
        "source": source,
        "startup_reveal": startup,
        "success_rate/paired t": t,
        "success_rate/two-sample t": {**t, "p": 0.5},
        "commands/paired t": t,
        "commands/two-sample t": {**t, "p": 0.5},
        "accuracy": {
            "windows": 10,
            "filter": 0.2,
            "constant_0.5": 0.15,
            "population_mean": 0.14,
            "reported": 0.25,
            "filter_corr": 0.3,
        },
    }


def test_the_summary_is_the_mean_ci_median_and_power_over_the_studies():
    diffs = [0.10, 0.02, 0.07, -0.01]
    done = [
        study("filter", True, 0.8, 0.8 + d, p, d * 3)
        for d, p in zip(diffs, [0.01, 0.3, 0.04, 0.9], strict=True)
    ]
    (row,) = [r for r in sources.summarise(done) if r["measure"] == "success_rate"]
    assert row["studies"] == 4
    assert row["effect_mean"] == pytest.approx(sum(diffs) / 4, abs=1e-12)
    ci = stats.t.interval(0.95, 3, loc=sum(diffs) / 4, scale=stats.sem(diffs))
    assert row["effect_ci"] == pytest.approx(ci, abs=1e-12)
    assert row["effect_median"] == pytest.approx(0.045, abs=1e-12)
    assert row["effect_range"] == pytest.approx((-0.01, 0.10), abs=1e-12)
    assert row["power_paired"] == 0.5 and row["power_two_sample"] == 0.0
    text = sources.markdown(done)
    assert "| yes (default) | filter (li-zhang-2024) | 4 | +4.5 [" in text
    assert "| the constant 0.5 | 0.150 [0.150, 0.150] |" in text
    one = sources.summarise(done[:1])[0]
    assert all(math.isnan(x) for x in one["effect_ci"])


@pytest.mark.slow
def test_a_run_writes_its_tables(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(SHORT)
    out = tmp_path / "out"
    args = ["--participants", "2", "--studies", "1", "--protocol", str(path), "--out", str(out)]
    done = run(*args, "--combos", "on:constant,off:constant")
    assert done.returncode == 0, done.stderr
    data = json.loads((out / "sources.json").read_text())
    assert data["complete"] and data["done"] == 2
    assert {(s["source"], s["startup_reveal"]) for s in data["studies"]} == {
        ("constant", True),
        ("constant", False),
    }
    text = (out / "sources.md").read_text()
    assert "| no | constant | 1 |" in text and "a repair revealed the gas" in text
    assert all("reveals" in s for s in data["studies"])
    assert "| no | constant | 1 |" in done.stdout
    again = run(*args, "--combos", "on:constant,off:constant")  # resumed: nothing left to run
    assert again.returncode == 0 and "1/2" not in again.stderr and "2/2" not in again.stderr
    assert json.loads((out / "sources.json").read_text())["studies"] == data["studies"]
    bad = run(*args, "--combos", "on:oracle")
    assert bad.returncode == 2 and "--combos" in bad.stderr


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "app.simulation.sources", *args],
        cwd=Path(__file__).resolve().parents[2],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )


def test_reveals_counts_the_games_a_repair_showed_the_gas_in(tmp_path):
    """With a constant source there is no drop, so repairs come only in the start-up windows:
    with the start-up reveal the first trust-preserved game shows the gas on the map for
    exactly those windows; without it no game reveals anything."""
    from app.simulation.study import simulate_study

    path = tmp_path / "p.yaml"
    path.write_text(SHORT)
    base = load_protocol(path)
    got = {}
    for startup in (True, False):
        url = f"sqlite:///{tmp_path / f'{startup}.sqlite'}"
        simulate_study(sources.with_reveal(base, startup), url, 1, seed=2, trust_source="constant")
        got[startup] = sources.reveals(url)
    on, off = got[True]["trust_preserved"], got[False]["trust_preserved"]
    assert on["games"] == off["games"] == base.main.trials_per_condition
    assert on["first"] == 1 and on["first_revealed"] == 1 and on["revealed"] == 1
    window, ticks = base.trust.window, base.game.tick_rate
    # shown from the first tick until the repair stops after the third window
    assert on["map_seconds"] == pytest.approx(3 * window, abs=2 / ticks)
    assert off["revealed"] == 0 and off["map_seconds"] == 0.0
    assert got[True]["baseline"]["revealed"] == got[False]["baseline"]["revealed"] == 0
