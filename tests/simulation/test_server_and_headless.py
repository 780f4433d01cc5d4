"""The headless path is the server's: a participant's logged inputs, replayed headless through
the same study code, reproduce the server's events, trust windows and autonomy changes exactly."""

from __future__ import annotations

import asyncio
import sqlite3
from pathlib import Path

import pytest

from app.bots.participant import run_bots
from app.data.db import make_engine, upgrade
from app.simulation.replay import ReplayPerson, load_logged
from app.simulation.study import headless_manager, take_part
from app.study.protocol import load_protocol
from app.study.service import StudyService
from tests.bots.conftest import start_server, stop_server

pytestmark = pytest.mark.slow

#: per table: the columns that must agree (everything but ids and wall-clock times)
TABLES = {
    "relational_events": "tick, position, time, sender, receiver, type, weight, text, strategy, data",
    "game_events": "tick, position, time, kind, actor, data",
    "trust_windows": "robot, window, t_start, t_end, tick, posterior, level, data",
    "autonomy_changes": "tick, time, robot, level, repair, source",
    "trial_inputs": "tick, position, source, kind, payload, accepted, reason",
    "outcomes": "tick, time, success, reason, n_commands, data",
}


def per_trial(db: Path, code: str) -> list[dict[str, list[tuple]]]:
    with sqlite3.connect(db) as con:
        (pid,) = con.execute("select id from study_participants where code = ?", (code,)).fetchone()
        trials = [
            t
            for (t,) in con.execute(
                "select trial_id from study_trials where participant_id = ? order by id", (pid,)
            )
        ]
        out = []
        for t in trials:
            rows = {}
            for table, cols in TABLES.items():
                order = "tick, position" if "position" in cols else "id"
                rows[table] = con.execute(
                    f"select {cols} from {table} where trial_id = ? order by {order}, id", (t,)
                ).fetchall()
            rows["trial"] = con.execute(
                "select seed, settings, autonomy, repair, controller, controller_config, kind "
                "from trials where id = ?",
                (t,),
            ).fetchall()
            out.append(rows)
        return out


def participant_row(db: Path, code: str) -> tuple:
    with sqlite3.connect(db) as con:
        return con.execute(
            "select seed, order_row, condition_order, assignment, reported_trust, grounding, "
            "status, position from study_participants where code = ?",
            (code,),
        ).fetchone()


def answers(db: Path, code: str) -> list[tuple]:
    with sqlite3.connect(db) as con:
        return con.execute(
            "select a.position, a.page, a.kind, a.condition, a.trial, a.item, a.value "
            "from survey_answers a join study_participants p on p.id = a.participant_id "
            "where p.code = ? order by a.id",
            (code,),
        ).fetchall()


def test_a_server_participant_replayed_headless_reproduces_its_trials_exactly(tmp_path):
    server = start_server(tmp_path, name="twoways", trials=2, limit=60.0, time_scale=40.0)
    try:
        (summary,) = asyncio.run(
            run_bots(1, server.url, seed=3, timeout=300, db=f"sqlite:///{server.db}")
        )
    finally:
        stop_server(server)
    code = summary["code"]
    assert summary["status"] == "completed"
    logged = load_logged(make_engine(f"sqlite:///{server.db}"), code)
    assert sum(len(v) for t in logged.inputs for v in t.values()) > 0

    protocol = load_protocol(server.protocol)
    headless_db = tmp_path / "headless.sqlite"
    url = f"sqlite:///{headless_db}"
    upgrade(url)

    async def replay() -> str:
        manager = headless_manager(protocol, url)
        await manager.start()
        try:
            service = StudyService(protocol, manager)
            p = await take_part(service, ReplayPerson(logged), logged.params, seed=logged.seed)
            return p.code
        finally:
            await manager.stop()

    replayed = asyncio.run(replay())

    server_trials = per_trial(server.db, code)
    headless_trials = per_trial(headless_db, replayed)
    assert len(server_trials) == len(headless_trials) == len(logged.inputs) >= 3
    for n, (a, b) in enumerate(zip(server_trials, headless_trials, strict=True)):
        for table in (*TABLES, "trial"):
            assert a[table] == b[table], f"trial {n + 1}: {table} differs"
        assert a["trust_windows"] or a["trial"][0][6] == "practice"
    main = [t for t in server_trials if t["trial"][0][6] == "main"]
    assert all(t["trust_windows"] for t in main)
    assert any(len(t["autonomy_changes"]) > 2 for t in main)  # trust-preserved moved autonomy
    assert participant_row(server.db, code) == participant_row(headless_db, replayed)
    assert answers(server.db, code) == answers(headless_db, replayed)
