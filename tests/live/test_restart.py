"""A real uvicorn server process, killed with SIGKILL mid-trial and started again."""

from __future__ import annotations

import asyncio

import pytest

from app.live.client import TrialClient
from tests.live.conftest import replayed_view, rows
from tests.live.server_process import ServerProcess

pytestmark = pytest.mark.slow

INPUTS = [
    {"kind": "inquire", "robot": "R1"},
    {"kind": "instruct", "robot": "R2", "building": 2},
    {"kind": "move", "target": 1},
    {"kind": "inquire", "robot": "R2"},
    {"kind": "instruct", "robot": "R1", "building": 4},
]


async def play_then_kill(server: ServerProcess, token: str) -> list[dict]:
    """Send the inputs (acked one by one), one more unacked, then SIGKILL the server."""
    client = await TrialClient.connect(f"{server.ws_base}/ws/trial/{token}")
    acks = []
    for inp in INPUTS:
        ack = await client.act(inp, timeout=10)
        acks.append(ack)
        await client.wait_for(lambda c, k=ack["tick"]: c.tick > k, timeout=10)  # the next tick
    await client.wait_for(lambda c: len(c.view["messages"]) >= 6, timeout=10)
    await client.send_input({"kind": "inquire", "robot": "R1"})  # may or may not be committed
    server.kill()
    await client.wait_for(lambda c: c.closed.is_set(), timeout=10)
    await client.close()
    return acks


def test_sigkill_then_resume_loses_no_acknowledged_event(tmp_path, db_url):
    first = ServerProcess(db_url, tmp_path / "server.log", "--time-scale", "5").start()
    try:
        token = first.new_trial(seed=5)
        acks = asyncio.run(play_then_kill(first, token))
    finally:
        first.stop()
    (trial_id,) = rows(db_url, "select id from trials where token = :t", t=token)[0]
    logged = dict(
        rows(db_url, "select seq, tick from trial_inputs where trial_id = :i", i=trial_id)
    )
    for ack in acks:  # every acknowledged input is there, at the tick its ack named
        assert logged[ack["seq"]] == ack["tick"]
    events_before = rows(
        db_url, "select * from relational_events where trial_id = :i order by id", i=trial_id
    )
    game_before = rows(
        db_url, "select * from game_events where trial_id = :i order by id", i=trial_id
    )
    commands = [e for e in events_before if e[5] == "H"]  # (sender column)
    assert len(commands) >= 4  # each acked command's relational event is durable

    second = ServerProcess(
        db_url, tmp_path / "server.log", "--time-scale", "5", "--restart-policy", "resume"
    ).start()
    try:
        status = second.get(f"/api/trials/{token}")
        assert status["status"] == "paused"
        assert status["tick"] >= max(a["tick"] for a in acks)

        async def resume():
            client = await TrialClient.connect(f"{second.ws_base}/ws/trial/{token}")
            state = (client.tick, client.status, dict(client.view), client.next_seq)
            ack = await client.act({"kind": "inquire", "robot": "R2"})
            await client.wait_for(lambda c: c.tick >= ack["tick"] + 12, timeout=10)
            await client.close()
            return state, ack

        (tick, client_status, view, next_seq), ack = asyncio.run(resume())
        assert tick == status["tick"] and client_status == "running"
        assert next_seq == max(logged) + 1
        # the resumed trial is exactly the committed one, replayed
        assert view == replayed_view(db_url, trial_id, 5, tick)
        assert ack["accepted"] and ack["tick"] > tick
    finally:
        second.stop()
    events_after = rows(
        db_url, "select * from relational_events where trial_id = :i order by id", i=trial_id
    )
    game_after = rows(
        db_url, "select * from game_events where trial_id = :i order by id", i=trial_id
    )
    assert events_after[: len(events_before)] == events_before  # nothing lost or rewritten
    assert game_after[: len(game_before)] == game_before
    assert len(events_after) >= len(events_before) + 2  # the new inquiry and its report
    keys = [(e[2], e[3]) for e in events_after]  # (tick, position) never logged twice
    assert len(keys) == len(set(keys))
    transitions = rows(
        db_url,
        "select from_status, to_status, reason from trial_transitions where trial_id = :i",
        i=trial_id,
    )
    assert ("running", "paused", "server restart") in transitions


def test_sigkill_then_replace_interrupts_and_starts_a_clean_trial(tmp_path, db_url):
    first = ServerProcess(db_url, tmp_path / "server.log", "--time-scale", "5").start()
    try:
        token = first.new_trial(seed=8)
        acks = asyncio.run(play_then_kill(first, token))
    finally:
        first.stop()
    (old_id,) = rows(db_url, "select id from trials where token = :t", t=token)[0]
    n_events = rows(db_url, "select count(*) from relational_events where trial_id = :i", i=old_id)

    second = ServerProcess(
        db_url, tmp_path / "server.log", "--time-scale", "5", "--restart-policy", "replace"
    ).start()
    try:
        old = second.get(f"/api/trials/{token}")
        assert old["status"] == "interrupted" and old["replaced_by"]
        new = second.get(f"/api/trials/{old['replaced_by']}")
        assert new["status"] == "pending" and new["n_inputs"] == 0
        assert rows(db_url, "select seed from trials where token = :t", t=new["token"]) == [(8,)]

        async def follow_old_link():
            client = await TrialClient.connect(f"{second.ws_base}/ws/trial/{token}")
            state = (client.tick, client.status, client.next_seq)
            ack = await client.act({"kind": "inquire", "robot": "R1"})
            await client.close()
            return state, ack

        (tick, status, next_seq), ack = asyncio.run(follow_old_link())
        assert status == "running" and tick <= 1 and next_seq == 1
        assert ack["accepted"]
    finally:
        second.stop()
    (new_id, replaces) = rows(
        db_url, "select id, replaces_id from trials where token = :t", t=old["replaced_by"]
    )[0]
    assert replaces == old_id
    # the interrupted trial keeps every committed event; the new one starts clean
    assert (
        rows(db_url, "select count(*) from relational_events where trial_id = :i", i=old_id)
        == n_events
    )
    assert rows(db_url, "select seq from trial_inputs where trial_id = :i", i=new_id) == [(1,)]
    assert len(acks) == len(INPUTS)


def test_client_reconnects_and_resends_what_was_not_acked(tmp_path, db_url):
    server = ServerProcess(db_url, tmp_path / "server.log", "--time-scale", "5").start()
    try:
        token = server.new_trial(seed=2)

        async def go():
            client = await TrialClient.connect(f"{server.ws_base}/ws/trial/{token}")
            first = await client.act({"kind": "inquire", "robot": "R1"})
            seq = await client.send_input({"kind": "inquire", "robot": "R2"})
            await client.ws.close()  # the connection drops, maybe before seq's ack
            await client.reconnect()  # fresh state, then the unacked input is sent again
            again = await client.wait_ack(seq)
            await client.wait_for(lambda c: len(c.view["messages"]) >= 4, timeout=10)
            await client.close()
            return first, seq, again, client.view

        first, seq, again, view = asyncio.run(go())
        assert first["accepted"] and again["seq"] == seq and again["accepted"]
        assert [m["type"] for m in view["messages"]].count("inquire") == 2
    finally:
        server.stop()
    (trial_id,) = rows(db_url, "select id from trials where token = :t", t=token)[0]
    assert rows(
        db_url, "select seq from trial_inputs where trial_id = :i order by seq", i=trial_id
    ) == [
        (1,),
        (2,),
    ]


def test_sigkill_with_grouped_commits_loses_no_acknowledged_input(tmp_path, db_url):
    """With a slow (emulated) sync, many ticks share one commit; a SIGKILL then still loses
    no acknowledged input, and no participant has seen a tick the log lacks."""
    env = {"SARTRUST_METRICS_ENABLED": "1", "SARTRUST_LIVE__DISK_SYNC_DELAY": "0.04"}
    server = ServerProcess(db_url, tmp_path / "server.log", "--time-scale", "5", env=env)
    server.add_experimenter("bench@localhost", "a password for the test")
    server.start()
    try:
        server.login("bench@localhost", "a password for the test")
        tokens = [server.new_trial(seed=20 + i) for i in range(4)]

        async def play():
            clients = [await TrialClient.connect(f"{server.ws_base}/ws/trial/{t}") for t in tokens]
            waiting = []
            for _ in range(3):
                for client in clients:
                    for inp in INPUTS:
                        seq = await client.send_input(inp)
                        waiting.append((client, seq))
                await asyncio.sleep(0.1)
            acks = [(c, await c.wait_ack(seq, timeout=20)) for c, seq in waiting]
            grouped = server.get("/api/metrics")["batches_per_commit"]
            for client in clients:  # more ticks go by, their commits grouped too
                await client.wait_for(lambda c: c.tick >= acks[-1][1]["tick"] + 10, timeout=20)
            seen = {c.url.rsplit("/", 1)[1]: c.tick for c in clients}
            server.kill()
            for client in clients:
                await client.wait_for(lambda c: c.closed.is_set(), timeout=10)
                await client.close()
            return [(c.url.rsplit("/", 1)[1], a) for c, a in acks], grouped, seen

        acks, grouped, seen = asyncio.run(play())
    finally:
        server.stop()
    assert grouped["mean"] > 1  # ticks of several clock slots shared commits
    assert len(acks) == 3 * len(tokens) * len(INPUTS)
    for token in tokens:
        (trial_id, committed_tick) = rows(
            db_url, "select id, tick from trials where token = :t", t=token
        )[0]
        logged = dict(
            rows(db_url, "select seq, tick from trial_inputs where trial_id = :i", i=trial_id)
        )
        for ack_token, ack in acks:  # every acknowledged input is there, at its tick
            if ack_token == token:
                assert logged[ack["seq"]] == ack["tick"]
        # nothing shown that was not committed: trials.tick is written at every tick that logs
        # anything and at least every checkpoint_ticks (10) ticks
        assert seen[token] < committed_tick + 10
