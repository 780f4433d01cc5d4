"""The human view (its schema and what it hides), the scripted human, `sartrust play`."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from app.cli import main
from app.game.engine import Game
from app.game.headless import play_trial
from app.game.inputs import Inquire, Instruct
from app.game.scenario import generate_scenario
from app.game.scripted_human import DEFAULT_THETA, ReactiveTrust, ScriptedHuman, theta_vector
from app.game.settings import DEFAULT_SETTINGS
from app.trust.events import RelationalEvent
from app.trust.statistics import STATISTIC_NAMES, StatisticsTracker
from tests.game.conftest import make_scenario

VIEW_KEYS = {
    "schema",
    "tick",
    "time",
    "time_left",
    "time_limit",
    "tick_rate",
    "map_size",
    "building_size",
    "robots",
    "commands",
    "shelter",
    "buildings",
    "delivered",
    "gas",
    "positions",
    "human",
    "actions",
    "messages",
    "last_rejected",
    "outcome",
    "presence",
}


def _game(seed=2, autonomy=0.5):
    return Game(
        generate_scenario(seed, DEFAULT_SETTINGS),
        DEFAULT_SETTINGS,
        {"R1": autonomy, "R2": autonomy},
        seed,
    )


def test_the_human_view_has_the_documented_schema_and_hides_the_gas():
    game = _game()
    view = game.human_view()
    assert set(view) == VIEW_KEYS and view["schema"] == 1
    assert view["gas"] is None and view["time_left"] == 300.0
    assert set(view["buildings"][0]) == {"id", "x", "y", "fire", "searched", "victims"}
    assert all(b["victims"] is None for b in view["buildings"])  # unknown until searched
    assert set(view["human"]) == {"x", "y", "location", "action", "target", "progress", "remaining"}
    assert set(view["positions"]) == {"H", "R1", "R2"}
    text = json.dumps(view)
    assert "gas_building" not in text and "explosion" not in text and "autonomy" not in text
    for _ in range(200):
        game.step()
    assert game.human_view()["gas"] is None  # robots know, the human does not
    full = game.full_state()
    assert full["gas_truth"]["building"] == game.gas_building and "agents" in full
    json.dumps(full)


def test_messages_in_the_view_carry_time_robot_type_and_text():
    game = _game()
    game.step([Inquire("R2")])
    for _ in range(10):
        game.step()
    entries = game.human_view()["messages"]
    assert [(m["time"], m["sender"], m["receiver"], m["type"]) for m in entries] == [
        (0.1, "H", "R2", "inquire"),
        (1.1, "R2", "H", "report"),
    ]
    assert entries[1]["text"].startswith("I'm ") and entries[1]["strategy"] is None


def test_a_gas_report_teaches_the_human_where_the_gas_is():
    scenario = make_scenario(
        [(10, 30, False), (90, 90, False)], gas_building=2, explosion_time=40.0
    )
    game = Game(scenario, DEFAULT_SETTINGS, {"R1": 0.5, "R2": 0.5}, 1)
    game.step()
    game.step([Inquire(game.gas_robot)])
    for _ in range(10):
        game.step()
    assert game.message_log[-1].text == "I'm going to Building 2 to shut down the gas leak."
    gas = game.human_view()["gas"]
    assert gas["building"] == 2 and gas["source"] == "message" and gas["density"] is None
    assert [e.tick for e in game.game_log if e.kind == "gas_learned"] == [12]


def test_the_scripted_human_samples_from_the_tracker_the_filter_uses():
    game, human = play_trial(6, {"R1": 0.5, "R2": 0.5})
    tracker = StatisticsTracker(("R1", "R2"))
    for e in game.relational_log:
        tracker.add(e)
    assert np.array_equal(tracker.endogenous(), human.tracker.endogenous())
    assert tracker.n_events == human.tracker.n_events
    sent = [(round(t + 0.1, 6), c) for t, c in human.commands]
    logged = [(e.time, e.receiver, e.type) for e in game.relational_log if e.sender == "H"]
    assert [(t, c.robot, c.kind) for t, c in sent] == logged
    # the trust that generated each command is on record
    for t, _ in human.commands:
        g = human.trust_at(t)
        assert set(g) == {"R1", "R2"} and all(0 <= v <= 1 for v in g.values())


def test_trust_can_be_constant_piecewise_or_a_function():
    h = ScriptedHuman(0, trust={"R1": 0.3, "R2": [(0, 0.9), (100, 0.2)]})
    assert h.trust_at(50) == {"R1": 0.3, "R2": 0.9}
    assert h.trust_at(100) == {"R1": 0.3, "R2": 0.2}
    h = ScriptedHuman(0, trust=lambda t: min(1.0, t / 300))
    assert h.trust_at(150) == {"R1": 0.5, "R2": 0.5}
    with pytest.raises(ValueError):
        ScriptedHuman(0, trust=1.5)
    with pytest.raises(ValueError):
        ScriptedHuman(0, trust={"R1": 0.5})
    with pytest.raises(ValueError):
        ScriptedHuman(0, theta={"trust": -1.0})
    assert list(theta_vector(DEFAULT_THETA)) == [DEFAULT_THETA[n] for n in STATISTIC_NAMES]
    assert isinstance(ScriptedHuman(0).reactive, ReactiveTrust)


def test_reactive_trust_drops_while_a_robot_looks_wrong_and_is_logged():
    _, human = play_trial(3, {"R1": 0.9, "R2": 0.9})
    values = [g for _, g in human.trust_log]
    assert values[0] == {"R1": 0.8, "R2": 0.8}
    assert min(min(g.values()) for g in values) < 0.4
    t, g = human.trust_log[700]
    assert human.trust_at(t) == g and human.trust_at(t + 0.05) == g


def test_commands_follow_the_brem_rates():
    """With baselines only, counts are Poisson with rate exp(baseline) per robot."""
    theta = {name: 0.0 for name in STATISTIC_NAMES}
    theta.update(baseline_inquire=math.log(0.05), baseline_instruct=math.log(0.02))
    inquiries = instructs = 0
    exposure = 0.0
    for seed in range(30):
        game, _ = play_trial(
            seed, {"R1": 0.5, "R2": 0.5}, human=ScriptedHuman(seed, theta=theta, trust=0.5)
        )
        exposure += game.outcome.time
        inquiries += sum(e.type == "inquire" for e in game.relational_log)
        instructs += sum(e.type == "instruct" for e in game.relational_log)
    for count, rate in ((inquiries, 0.1), (instructs, 0.04)):  # two robots
        expected = rate * exposure
        assert abs(count - expected) < 4 * math.sqrt(expected)


@pytest.mark.slow
def test_the_game_is_neither_trivial_nor_hopeless():
    """SPEC/issue: over 50 seeds, success at autonomy 0.9 in [0.6, 0.95], at 0.1 >= 0.2 lower."""
    rates = {}
    for autonomy in (0.9, 0.1):
        wins = sum(
            play_trial(seed, {"R1": autonomy, "R2": autonomy})[0].outcome.success
            for seed in range(50)
        )
        rates[autonomy] = wins / 50
    assert 0.6 <= rates[0.9] <= 0.95
    assert rates[0.1] <= rates[0.9] - 0.2


def test_play_prints_a_byte_identical_summary_and_writes_events(tmp_path, capsys):
    out = tmp_path / "events.csv"
    assert main(["play", "--seed", "4", "--autonomy", "0.9,0.1", "--events-out", str(out)]) == 0
    first = capsys.readouterr().out
    assert main(["play", "--seed", "4", "--autonomy", "0.9,0.1", "--events-out", str(out)]) == 0
    assert capsys.readouterr().out == first
    summary = json.loads(first)
    assert summary["outcome"] in ("success", "failure") and summary["seed"] == 4
    assert {"reason", "duration", "commands", "events"} <= set(summary)
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["trial", "time", "sender", "receiver", "type", "weight"]
    assert summary["commands"] == sum(r["type"] in ("inquire", "instruct") for r in rows)
    assert summary["events"]["instruct"] == sum(r["type"] == "instruct" for r in rows)
    events = [
        RelationalEvent(float(r["time"]), r["sender"], r["receiver"], r["type"], float(r["weight"]))
        for r in rows
    ]
    assert [e.time for e in events] == sorted(e.time for e in events)


def test_play_refuses_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        main(["play", "--seed", "1", "--autonomy", "0.5"])
    assert "two levels" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["play", "--seed", "1", "--trust", "0.5,x"])


def test_play_with_a_constant_trust(capsys):
    assert main(["play", "--seed", "2", "--trust", "0.8,0.3"]) == 0
    assert json.loads(capsys.readouterr().out)["trust"] == {"R1": 0.8, "R2": 0.3}


def test_an_instruction_from_the_view_is_applied_next_tick():
    game = _game()
    game.step()
    game.step([Instruct("R1", 2)])
    assert game.relational_log[0].time == 0.2


def test_the_same_view_twice_carries_no_second_hazard():
    theta = {name: 0.0 for name in STATISTIC_NAMES}
    theta["baseline_inquire"] = 8.0  # about one command every tick
    human = ScriptedHuman(1, theta=theta, trust=0.5)
    game = _game()
    view = game.human_view()
    assert any(isinstance(i, Inquire) for i in human.decide(view))
    assert not any(isinstance(i, Inquire | Instruct) for i in human.decide(view))
    assert len(human.trust_log) == 1


def test_the_scripted_human_plays_the_same_from_json_views():
    """What a websocket bot receives (the view through JSON) gives the very same trial."""
    direct, _ = play_trial(9, {"R1": 0.3, "R2": 0.7})
    game = Game(generate_scenario(9, DEFAULT_SETTINGS), DEFAULT_SETTINGS, {"R1": 0.3, "R2": 0.7}, 9)
    human = ScriptedHuman(9)
    while game.outcome is None:
        game.step(human.decide(json.loads(json.dumps(game.human_view()))))
    assert game.relational_log == direct.relational_log and game.outcome == direct.outcome


def test_play_is_byte_identical_across_processes():
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    outs = []
    for hashseed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": hashseed}
        proc = subprocess.run(
            [sys.executable, "-m", "app.cli", "play", "--seed", "11", "--autonomy", "0.3,0.6"],
            cwd=root,
            env=env,
            capture_output=True,
            check=True,
        )
        outs.append(proc.stdout)
    assert outs[0] == outs[1] and outs[0].endswith(b"}\n")
