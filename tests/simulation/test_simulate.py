"""`sartrust simulate`: a whole study headless, seeded, stored as the server stores it."""

from __future__ import annotations

import asyncio
import csv
import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from app.data.db import upgrade
from app.participants import SyntheticParticipant
from app.simulation.study import SyntheticPerson, headless_manager, take_part
from app.study.protocol import load_protocol
from app.study.service import StudyService

REPO = Path(__file__).resolve().parents[2]
SHORT = """\
name: simshort
practice: {min_trials: 1, max_trials: 2}
main: {trials_per_condition: 2}
game: {time_limit: 60, explosion_time_min: 40, explosion_time_max: 55, gas_replan_density: 0.9}
"""


def sartrust(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


def rows(db: Path, query: str) -> list[tuple]:
    with sqlite3.connect(db) as con:
        return con.execute(query).fetchall()


@pytest.fixture
def short(tmp_path: Path) -> Path:
    path = tmp_path / "short.yaml"
    path.write_text(SHORT)
    return path


@pytest.mark.slow
def test_simulate_runs_a_study_and_the_same_seed_gives_the_same_study(tmp_path, short):
    results = []
    for run in ("a", "b"):
        db = tmp_path / f"{run}.sqlite"
        done = sartrust(
            "simulate", "--participants", "2", "--seed", "4", "--protocol", str(short),
            "--db", f"sqlite:///{db}",
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        summary = json.loads(done.stdout)
        assert summary["participants"] == summary["completed"] == 2
        assert set(summary["by_condition"]) == {"baseline", "trust_preserved"}
        assert sum(c["trials"] for c in summary["by_condition"].values()) == 8
        assert "participants [" in done.stderr  # the progress bar
        results.append(
            rows(
                db,
                "select p.order_row, p.seed, st.phase, st.condition, st.seed, o.tick, o.reason, "
                "o.n_commands from study_trials st join study_participants p "
                "on p.id = st.participant_id join outcomes o on o.trial_id = st.trial_id "
                "order by st.id",
            )
        )
        assert rows(db, "select count(*) from latent_trust")[0][0] > 0
        # the protocol is stored with the study: export needs no --protocol
        assert summary["study_record"] == "created (closed), protocol stored"
        assert rows(db, "select status, protocol_text from studies") == [
            ("closed", short.read_text())
        ]
        if run == "a":
            out = tmp_path / "export"
            done = sartrust("export", "--db", f"sqlite:///{db}", "--out", str(out), "--quiet")
            assert done.returncode == 0, done.stderr
            assert (out / "protocol.yaml").read_text() == short.read_text()
            header = (out / "participants_wide.csv").read_text().splitlines()[0].split(",")
            assert len(header) == 24 and "trust_preserved_improve" in header
    assert results[0] == results[1]
    assert {r[0] for r in results[0]} == {0, 1}  # counterbalanced: one order each


@pytest.mark.slow
def test_simulate_refuses_bad_arguments_and_writes_nothing(tmp_path, short):
    db = tmp_path / "bad.sqlite"
    done = sartrust("simulate", "--participants", "0", "--db", f"sqlite:///{db}")
    assert done.returncode == 2 and "at least 1" in done.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("main: {trials_per_condition: 0}\n")
    done = sartrust(
        "simulate", "--participants", "1", "--protocol", str(bad), "--db", f"sqlite:///{db}"
    )
    assert done.returncode == 2 and "bad.yaml" in done.stderr
    assert not db.exists()


@pytest.mark.slow
def test_latent_trust_in_the_export_equals_the_models_own_record(tmp_path, short):
    protocol = load_protocol(short)
    db = tmp_path / "one.sqlite"
    url = f"sqlite:///{db}"
    upgrade(url)
    person = SyntheticParticipant(77, protocol.participants)

    async def one() -> None:
        manager = headless_manager(protocol, url)
        await manager.start()
        try:
            service = StudyService(protocol, manager)
            await take_part(service, SyntheticPerson(person, 10.0, 30.0), {}, seed=5)
        finally:
            await manager.stop()

    asyncio.run(one())
    out = tmp_path / "export"
    done = sartrust("export", "--db", url, "--out", str(out), "--protocol", str(short))
    assert done.returncode == 0, done.stderr
    with open(out / "latent_trust.csv", newline="") as f:
        exported = list(csv.DictReader(f))
    trial_ids = [t for (t,) in rows(db, "select trial_id from study_trials order by id")]
    expected = []
    for trial_id, player in zip(trial_ids, person.trials, strict=True):
        for r in player.trust_windows(10.0):
            expected.append(
                (trial_id, r["robot"], r["window"], r["t_start"], r["t_end"], r["trust_mean"],
                 r["trust_end"], "app.participants", 77)
            )  # fmt: skip
    got = [
        (int(r["trial"]), r["robot"], int(r["window"]), float(r["t_start"]), float(r["t_end"]),
         float(r["trust_mean"]), float(r["trust_end"]), r["model"], int(r["model_seed"]))
        for r in exported
    ]  # fmt: skip
    assert sorted(got) == sorted(expected)
    # the main phase's latent windows are the filter's windows
    filtered = set(rows(db, "select trial_id, robot, window, t_start, t_end from trust_windows"))
    assert filtered and filtered <= {g[:5] for g in got}


@pytest.mark.slow
def test_simulate_reports_the_outcomes_counts_as_stored(tmp_path, short):
    """Half the synthetic participants lapse on an attention check that ends the study: the
    summary's outcome counts are the database's, every outcome named."""
    from app.study.protocol.outcomes import OUTCOME_NAMES

    lapsing = tmp_path / "lapsing.yaml"
    lapsing.write_text(
        short.read_text()
        + "attention_checks:\n  enabled: true\n  on_exclusion: end\n  items: [{id: att1, "
        "text: 'Please answer 7 here.', expected: 7, after: instructions}]\n"
        + "participants: {surveys: {attention_lapse: 0.5}}\n"
    )
    db = tmp_path / "lapse.sqlite"
    done = sartrust(
        "simulate", "--participants", "6", "--seed", "3", "--protocol", str(lapsing),
        "--db", f"sqlite:///{db}", "--quiet",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    counts = json.loads(done.stdout)["outcomes"]
    assert list(counts) == list(OUTCOME_NAMES)
    stored = dict(rows(db, "select outcome, count(*) from study_participants group by outcome"))
    assert counts == {name: stored.get(name, 0) for name in OUTCOME_NAMES}
    assert sum(counts.values()) == 6
    assert counts["completed"] > 0 and counts["failed_attention"] > 0
