"""``sartrust db backup`` / ``db restore``: a copy taken while bots play a study and a trial is
being acknowledged holds every row committed before it, restores into an empty database, and
a server started on it resumes the trial that was running. SQLite and PostgreSQL."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sqlalchemy import create_engine, select

from app.data.db import current_revision
from app.data.schema import metadata
from app.live.client import TrialClient
from tests.live.conftest import replayed_view, rows
from tests.live.server_process import REPO, ServerProcess, kill_tree

#: tables whose rows are written once and never changed: compared whole, not just by key
APPEND_ONLY = {
    "trial_inputs", "game_events", "relational_events", "trial_transitions", "trust_windows",
    "autonomy_changes", "study_transitions", "outcomes", "survey_answers", "console_actions",
}  # fmt: skip


def sartrust(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args], cwd=REPO, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip


def snapshot(url: str) -> dict[str, dict[tuple, tuple]]:
    """Every committed row of every table, by primary key (JSON as stored text)."""
    from tests.live.conftest import as_stored

    engine = create_engine(url)
    try:
        out: dict[str, dict[tuple, tuple]] = {}
        with engine.connect() as conn:
            for table in metadata.sorted_tables:
                keys = [table.columns.keys().index(c.name) for c in table.primary_key]
                found = {}
                for r in conn.execute(select(table)):
                    row = tuple(as_stored(v) for v in r)
                    found[tuple(row[k] for k in keys)] = row
                out[table.name] = found
        return out
    finally:
        engine.dispose()


def target_url(kind: str, tmp_path: Path, request: pytest.FixtureRequest) -> str:
    if kind == "sqlite":
        return f"sqlite:///{tmp_path / 'restored.sqlite'}"
    return request.getfixturevalue("pg_cluster").new_database()


def wait_until(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(what)
        time.sleep(0.2)


INPUTS = [
    {"kind": "inquire", "robot": "R1"},
    {"kind": "instruct", "robot": "R2", "building": 2},
    {"kind": "inquire", "robot": "R2"},
    {"kind": "instruct", "robot": "R1", "building": 4},
]


@pytest.mark.slow
def test_a_backup_taken_mid_study_restores_every_committed_row_and_resumes(
    tmp_path, database, request
):
    kind = "sqlite" if database.startswith("sqlite") else "postgresql"
    server = ServerProcess(database, tmp_path / "server.log", "--time-scale", "2").start()
    bots = None
    try:
        # load: bots play the default study (practice, then the conditions' games) ...
        bots = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "bots", "2", "--server", server.base,
             "--seed", "3", "--practice-trials", "1"],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        wait_until(
            lambda: rows(database, "select count(*) from trial_inputs")[0][0] >= 3,
            300, "the bots logged no inputs",
        )  # fmt: skip
        token = server.new_trial(seed=5)
        backup = tmp_path / f"study.{kind}.backup"

        async def play_and_back_up() -> tuple[list[dict], subprocess.CompletedProcess]:
            # ... and a demo trial whose inputs are acknowledged, its socket open during the copy
            client = await TrialClient.connect(f"{server.ws_base}/ws/trial/{token}")
            try:
                acks = [await client.act(inp, timeout=20) for inp in INPUTS]
                await client.wait_for(lambda c: c.tick > acks[-1]["tick"], timeout=20)
                done = await asyncio.to_thread(
                    sartrust, "db", "backup", "--db", database, "--out", str(backup)
                )
                return acks, done
            finally:
                await client.close()

        before = snapshot(database)  # committed before the backup starts
        acks, done = asyncio.run(play_and_back_up())
        assert done.returncode == 0, done.stderr
        assert f"({kind}," in done.stdout
        assert f"schema {current_revision(database)})" in done.stdout
        # the study went on around the copy: the bots keep committing after it
        n_backup_inputs = sum(1 for _ in before["trial_inputs"])
        wait_until(
            lambda: rows(database, "select count(*) from trial_inputs")[0][0]
            > n_backup_inputs + 20,
            300, "the bots stopped playing",
        )  # fmt: skip
    finally:
        if bots is not None:
            bots.kill()
            bots.wait(10)
        kill_tree(server.proc)  # the machine is lost: only the backup remains

    restored = target_url(kind, tmp_path, request)
    done = sartrust("db", "restore", "--db", restored, str(backup))
    assert done.returncode == 0, done.stderr
    got = snapshot(restored)
    for table, found in before.items():
        missing = set(found) - set(got[table])
        assert not missing, (table, sorted(missing)[:5])
        if table in APPEND_ONLY:
            changed = [k for k, row in found.items() if got[table][k] != row]
            assert not changed, (table, changed[:5])
    assert len(got["trial_inputs"]) >= 3 + len(INPUTS)
    if kind == "sqlite":  # PostgreSQL's restore checked the foreign keys as it loaded them
        assert rows(restored, "pragma foreign_key_check") == []

    (trial_id,) = rows(restored, "select id from trials where token = :t", t=token)[0]
    logged = dict(
        rows(restored, "select seq, tick from trial_inputs where trial_id = :i", i=trial_id)
    )
    for ack in acks:  # every acknowledged input is in the copy, at the tick its ack named
        assert logged[ack["seq"]] == ack["tick"]

    second = ServerProcess(
        restored, tmp_path / "restored.log", "--time-scale", "2", "--restart-policy", "resume"
    ).start()
    try:
        status = second.get(f"/api/trials/{token}")
        assert status["status"] == "paused"

        async def resume():
            client = await TrialClient.connect(f"{second.ws_base}/ws/trial/{token}")
            state = (client.tick, client.status, dict(client.view), client.next_seq)
            ack = await client.act({"kind": "inquire", "robot": "R2"}, timeout=20)
            await client.close()
            return state, ack

        (tick, client_status, view, next_seq), ack = asyncio.run(resume())
        assert client_status == "running" and tick == status["tick"]
        assert tick >= acks[-1]["tick"] and next_seq == max(logged) + 1
        assert view == replayed_view(restored, trial_id, 5, tick)  # exactly the copied trial
        assert ack["accepted"] and ack["tick"] > tick
        assert second.get("/api/health/ready") == {"ok": True, "database": "writable"}
    finally:
        second.stop()


@pytest.mark.slow
def test_backup_and_restore_refuse_what_would_lose_data(tmp_path, database, request):
    kind = "sqlite" if database.startswith("sqlite") else "postgresql"
    assert sartrust("db", "upgrade", "--db", database).returncode == 0
    out = tmp_path / "b.backup"
    assert sartrust("db", "backup", "--db", database, "--out", str(out)).returncode == 0
    size = out.stat().st_size

    again = sartrust("db", "backup", "--db", database, "--out", str(out))
    assert again.returncode == 1 and "exists" in again.stderr
    assert out.stat().st_size == size  # a backup is never overwritten

    # a database that has tables is never restored over
    over = sartrust("db", "restore", "--db", database, str(out))
    assert over.returncode == 1 and "restoring never overwrites" in over.stderr

    # the wrong kind of file, or of database
    (tmp_path / "notes.txt").write_text("not a backup\n")
    target = target_url(kind, tmp_path, request)
    bad = sartrust("db", "restore", "--db", target, str(tmp_path / "notes.txt"))
    assert bad.returncode == 1 and "not a SARTrust backup" in bad.stderr
    other = f"sqlite:///{tmp_path / 'other.sqlite'}" if kind == "postgresql" else None
    if other is not None:
        cross = sartrust("db", "restore", "--db", other, str(out))
        assert cross.returncode == 1 and "postgresql backup" in cross.stderr
        assert not (tmp_path / "other.sqlite").exists()
    assert not list(tmp_path.glob("*.partial"))

    ok = sartrust("db", "restore", "--db", target, str(out))
    assert ok.returncode == 0, ok.stderr
    assert rows(target, "select version_num from alembic_version") == rows(
        database, "select version_num from alembic_version"
    )
