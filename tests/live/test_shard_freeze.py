"""A worker frozen for longer than its lease (a stopped process, a paused machine) while the
other takes its trials over: once it runs again it writes nothing into those trials (its commits
check the leases) and stops hosting them, and the trials go on, consistent, on the other."""

from __future__ import annotations

import asyncio
import os
import signal
import time

import pytest

from tests.live.conftest import replayed_view, rows
from tests.live.test_shard import (  # noqa: F401 (proxy_or_skip: a fixture)
    INPUTS,
    LEASES,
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
            frozen_at = time.monotonic()
            try:
                taken = {}
                for token in moved:  # their participants come back through the proxy: b
                    client = clients[token]
                    await client.close()
                    await reconnect(client, timeout=40)
                    acked[token].append(await client.act(INPUTS[2], timeout=15))
                    taken[token] = client
                assert set(hosts(db_url)[t] for t in moved) == {"b"}
                assert time.monotonic() - frozen_at > float(
                    LEASES["SARTRUST_HOSTING__LEASE_SECONDS"]
                )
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
            return moved, acked, views

        moved, acked, views = asyncio.run(scenario())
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
