"""A worker frozen for longer than its lease (a stopped process, a paused machine) while the
other takes its trials over: once it runs again it writes nothing into those trials (its commits
check the leases) and stops hosting them, and the trials go on, consistent, on the other."""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import time
from collections import defaultdict

import pytest

from app.live.client import TrialClient
from tests.live.server_process import ProxyProcess, ServerProcess
from tests.live.test_shard import (  # noqa: F401 (proxy_or_skip: a fixture)
    INPUTS,
    LEASES,
    hosts,
    proxy_or_skip,
    reconnect,
    replayed_view,
    rows,
)

pytestmark = [pytest.mark.slow, pytest.mark.postgresql]


@pytest.mark.usefixtures("proxy_or_skip")
def test_a_frozen_worker_writes_nothing_into_the_trials_taken_over(tmp_path, pg_cluster):
    db_url = pg_cluster.new_database()
    args = ("--hosting", "shared", "--time-scale", "5")
    a_log = tmp_path / "a.log"
    a = ServerProcess(db_url, a_log, *args, "--worker-name", "a", env=LEASES)
    b = ServerProcess(db_url, tmp_path / "b.log", *args, "--worker-name", "b", env=LEASES)
    a.start()
    b.start()
    proxy = ProxyProcess([f"127.0.0.1:{a.port}", f"127.0.0.1:{b.port}"], tmp_path / "proxy.log")
    try:
        proxy.start()

        async def scenario():
            clients: dict[str, TrialClient] = {}
            acked: dict[str, list[dict]] = defaultdict(list)
            for seed in range(40):  # trials until worker a hosts two
                token = proxy.new_trial(seed=seed)
                client = await TrialClient.connect(f"{proxy.ws_base}/ws/trial/{token}")
                clients[token] = client
                acked[token].append(await client.act(INPUTS[0], timeout=15))
                if sum(1 for t in clients if hosts(db_url).get(t) == "a") >= 2:
                    break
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
    finally:
        for process in (a, b):
            with contextlib.suppress(OSError, AttributeError):
                os.kill(process.proc.pid, signal.SIGCONT)
        proxy.stop()
        b.stop()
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
