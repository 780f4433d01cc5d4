"""Ablations as protocols: four conditions (autonomy adaptation x repair) in a Latin square."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from app.autonomy.strategies import FixedRepairSA, make_strategy
from app.game.engine import Game
from app.game.inputs import Instruct
from app.game.scenario import generate_scenario
from app.game.settings import DEFAULT_SETTINGS
from app.study.flow import condition_orders
from app.study.protocol import AutonomySettings, load_protocol

REPO = Path(__file__).resolve().parents[2]
ABLATION = REPO / "study_protocols" / "ablation-2x2.yaml"


def test_the_ablation_protocol_is_a_2x2_in_a_balanced_latin_square():
    p = load_protocol(ABLATION)
    ids = [c.id for c in p.main.conditions]
    assert ids == ["fixed_none", "fixed_repair", "adaptive_none", "adaptive_repair"]
    assert [c.strategy for c in p.main.conditions] == [
        "baseline", "fixed_repair", "trust_preserved", "trust_preserved",
    ]  # fmt: skip
    assert p.autonomy_for("adaptive_none").repair.enabled() == frozenset()
    assert p.autonomy_for("fixed_repair").repair.enabled() == p.autonomy.repair.enabled() != set()
    orders = condition_orders(p)
    assert len(orders) == 4
    for position in range(4):
        assert sorted(o[position] for o in orders) == sorted(ids)
    pairs = Counter((o[i], o[i + 1]) for o in orders for i in range(3))
    assert len(pairs) == 12 and set(pairs.values()) == {1}  # every ordered pair once


def test_fixed_repair_keeps_the_reported_autonomy_and_repairs_in_revolutionary_windows():
    settings = AutonomySettings()
    s = make_strategy("fixed_repair", ("R1", "R2"), settings, reported={"R1": 0.95, "R2": 0.3})
    assert isinstance(s, FixedRepairSA)
    start = s.begin_trial({"R1": 0.5, "R2": 0.5})
    assert {r: d.autonomy for r, d in start.items()} == {"R1": 0.9, "R2": 0.3}
    assert start["R1"].repair == settings.repair.enabled()  # the initial windows
    levels = [0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1, 0.1, 0.1]
    repairs = []
    for level in levels:
        record = s.after_window("R1", level, 10.0)
        assert record.decision.autonomy == 0.9
        repairs.append(bool(record.decision.repair))
    # initial windows 1-3 (repair decided for windows 2, 3), then none, then the drop at
    # window 5 (D = -0.04/s) repairs the 3 windows after it
    assert repairs == [True, True, False, False, True, True, True, False, False]


def test_a_repair_that_reveals_the_gas_is_a_game_event():
    settings = DEFAULT_SETTINGS
    game = Game(generate_scenario(3, settings), settings, {"R1": 0.9, "R2": 0.9}, 3)
    gas = game.full_state()["gas_truth"]["building"]
    game.set_repair("R1", {"show_critical_states"})
    events = [e for e in game.step().game_events if e.kind == "gas_revealed"]
    assert [(e.actor, e.data["strategy"], e.data["shown"], e.data["building"]) for e in events] == [
        ("R1", "show_critical_states", True, gas)
    ]
    game.set_repair("R1", set())
    (off,) = [e for e in game.step().game_events if e.kind == "gas_revealed"]
    assert off.data["shown"] is False
    # seek confirmation: the refusal gives the gas building and density
    game.set_repair("R2", {"seek_confirmation"})
    revealed = []
    for _ in range(600):
        target = next(b for b in range(1, 7) if b != gas)
        result = game.step([Instruct("R2", target)] if game.tick % 20 == 0 else [])
        revealed += [e for e in result.game_events if e.kind == "gas_revealed"]
        if any(e.data["strategy"] == "seek_confirmation" for e in revealed):
            break
    seek = [e for e in revealed if e.data["strategy"] == "seek_confirmation"]
    assert seek and seek[0].actor == "R2" and seek[0].data["building"] == gas
    assert 0.0 <= seek[0].data["density"] <= 1.0


@pytest.mark.slow
def test_an_ablation_study_simulates_with_each_order_once(tmp_path):
    short = tmp_path / "ablation.yaml"
    text = ABLATION.read_text().replace("trials_per_condition: 4", "trials_per_condition: 1")
    short.write_text(text + "practice: {min_trials: 1, max_trials: 1}\n")
    db = tmp_path / "ablation.sqlite"
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "simulate", "--participants", "4", "--seed", "2",
         "--protocol", str(short), "--db", f"sqlite:///{db}", "--quiet"],
        cwd=REPO, capture_output=True, text=True, timeout=900, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert set(summary["by_condition"]) == {
        "fixed_none", "fixed_repair", "adaptive_none", "adaptive_repair",
    }  # fmt: skip
    with sqlite3.connect(db) as con:
        rows = dict(con.execute("select order_row, count(*) from study_participants group by 1"))
        assert rows == {0: 1, 1: 1, 2: 1, 3: 1}
        repairs = dict(
            con.execute(
                "select st.condition, count(e.id) from study_trials st left join "
                "relational_events e on e.trial_id = st.trial_id and e.type = 'repair' "
                "where st.phase = 'main' group by 1"
            )
        )
        assert repairs["fixed_none"] == repairs["adaptive_none"] == 0
        moved = dict(
            con.execute(
                "select st.condition, count(a.id) from study_trials st join autonomy_changes a "
                "on a.trial_id = st.trial_id where st.phase = 'main' and a.level is not null "
                "and a.source = 'controller' group by 1"
            )
        )
        assert moved.get("fixed_none", 0) == moved.get("fixed_repair", 0) == 0
