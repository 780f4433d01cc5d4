"""`python -m app.simulation.difficulty`: success by autonomy, reproducible, bad input refused."""

from __future__ import annotations

import json

from app.simulation.cli import SIM_PROTOCOL
from app.simulation.difficulty import main, play_one, success_by_autonomy
from app.study.protocol import load_protocol


def test_success_by_autonomy_counts_the_games_it_plays(capsys):
    protocol = load_protocol(SIM_PROTOCOL)
    assert main(["--trials", "3", "--autonomy", "0.1,0.9", "--seed", "1000"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["protocol"] == "li-zhang-2024-sim" and set(printed["by_autonomy"]) == {
        "0.1",
        "0.9",
    }
    for level, row in printed["by_autonomy"].items():
        outcomes = [play_one(protocol, 1000 + i, float(level)) for i in range(3)]
        wins = sum(o["result"] == "success" for o in outcomes)
        assert row == {
            "games": 3,
            "successes": wins,
            "explosions": sum(o["reason"] == "explosion" for o in outcomes),
            "success_rate": round(wins / 3, 4),
        }
    assert success_by_autonomy(protocol, [0.1, 0.9], 3, 1000) == printed["by_autonomy"]


def test_bad_levels_and_counts_are_refused(capsys):
    for argv in (
        ["--autonomy", "1.5"],
        ["--autonomy", "x"],
        ["--trials", "0"],
        ["--protocol", "nope.yaml"],
    ):
        assert main(argv) == 2
    assert "difficulty:" in capsys.readouterr().err
