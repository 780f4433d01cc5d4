"""A worker frozen for longer than its lease (a stopped process, a paused machine) while the
other takes its trials over: once it runs again it writes nothing into those trials (its commits
check the leases) and stops hosting them, and the trials go on, consistent, on the other.

The lease runs out while the worker is frozen because the test ends it (``expire_once_asked``),
not after some seconds: on a busy machine a short lease also ran out for the worker that was
not frozen."""

from __future__ import annotations

import asyncio
import os
import signal
import time

import pytest

from tests.live.conftest import replayed_view, rows
from tests.live.test_shard import (  # noqa: F401 (proxy_or_skip: a fixture)
    INPUTS,
    expire_once_asked,
    hosts,
    open_trials,
    proxy_or_skip,
    reconnect,
    workers_behind_proxy,
)

pytestmark = [pytest.mark.slow, pytest.mark.postgresql]


@pytest.mark.usefixtures("proxy_or_skip")
def test_a_frozen_worker_writes_nothing_into_the_trials_taken_over(tmp_path, pg_cluster):
    db_url = pg_cluster.new_database()
    a_log = tmp_path / "a.log"
    with workers_behind_proxy(tmp_path, db_url) as (workers, proxy):
        a = workers["a"]

        async def scenario():
            clients, acked, _ = await open_trials(proxy, db_url, {"a": 2, "b": 1})
            held = hosts(db_url)
            moved = [t for t in clients if held[t] == "a"]
            for token in moved:
                acked[token].append(await clients[token].act(INPUTS[1], timeout=15))
            os.kill(a.proc.pid, signal.SIGSTOP)  # the server process; its writer idles
            try:
                for token in moved:  # their participants come back through the proxy: b
                    await clients[token].close()
                # the first one reaches b while a's heartbeat is still valid: b asks a for the
                # trial and waits, until a's lease runs out (the test ends it)
                back = asyncio.ensure_future(reconnect(clients[moved[0]], timeout=120))
                expired = await expire_once_asked(db_url, "a", moved[0])
                await back
                taken = {}
                for token in moved:
                    client = clients[token]
                    if token != moved[0]:
                        await reconnect(client, timeout=40)
                    acked[token].append(await client.act(INPUTS[2], timeout=15))
                    taken[token] = client
                assert set(hosts(db_url)[t] for t in moved) == {"b"}
            finally:
                os.kill(a.proc.pid, signal.SIGCONT)
            # a runs again: its clock steps the rooms it still has in memory, their old sockets
            # close; none of that may reach the database
            deadline = time.monotonic() + 20
            while "dropping its" not in a_log.read_text() and time.monotonic() < deadline:
                await asyncio.sleep(0.2)
            for token in moved:  # b's trials go on
                acked[token].append(await taken[token].act(INPUTS[0], timeout=15))
            views = {t: (taken[t].tick, dict(taken[t].view)) for t in moved}
            for client in clients.values():
                await client.close()
            return moved, acked, views, expired

        moved, acked, views, expired = asyncio.run(scenario())
        # a leaves first: b, stopped first, would give its leases up and a's sweep take its
        # paused trials over (correctly, but after what this test checks)
        a.stop()
    for token in moved:
        ((trial_id, seed, status),) = rows(
            db_url, "select id, seed, status from trials where token = :t", t=token
        )
        logged = dict(rows(db_url, "select seq, tick from trial_inputs "
                                   "where trial_id = :i and seq is not null", i=trial_id))  # fmt: skip
        for ack in acked[token]:
            assert logged[ack["seq"]] == ack["tick"], (token, ack)
        keys = rows(db_url, "select tick, position from relational_events where trial_id = :i",
                    i=trial_id)  # fmt: skip
        assert len(keys) == len(set(keys))
        transitions = rows(
            db_url,
            "select from_status, to_status, reason from trial_transitions "
            "where trial_id = :i order by id",
            i=trial_id,
        )
        taken_over = transitions.index(("running", "paused", "host lost"))
        ((at,),) = rows(db_url, "select at from trial_transitions where trial_id = :i and "
                                "reason = 'host lost'", i=trial_id)  # fmt: skip
        assert at >= expired  # b took the trial only once a's heartbeat had run out
        # after b took it over, b's transitions only (its participant back, then gone at the
        # end): a's room, whose socket closed when a ran again, wrote nothing
        assert transitions[taken_over + 1 :] == [
            ("paused", "running", "reconnected"),
            ("running", "paused", "disconnected"),
        ], transitions
        assert status == "paused"
        # the log b wrote replays to exactly what b's participant saw
        tick, view = views[token]
        assert view == replayed_view(db_url, trial_id, seed, tick)
    assert "dropping its" in a_log.read_text()  # a found it had been cut off and stopped hosting
