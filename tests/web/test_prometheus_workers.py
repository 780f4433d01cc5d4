"""Prometheus metrics of ``sartrust serve --workers 2``: ``/metrics`` on either worker adds up
both workers' (parsed with prometheus_client's own parser); ``?scope=worker`` is one worker's."""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys

import httpx
import pytest

from app.live.client import TrialClient
from app.web.prometheus import merge
from tests.admission import AGREE
from tests.live.server_process import (
    REPO,
    consecutive_free_ports,
    demo_trial,
    kill_tree,
    notify_socket,
    wait_ready,
)
from tests.web.test_prometheus import INPUTS, TOKEN, check_histogram, parse

AUTH = {"Authorization": f"Bearer {TOKEN}"}


def scrape(base: str, **params: str) -> dict[str, dict]:
    r = httpx.get(f"{base}/metrics", headers=AUTH, params=params, timeout=30)
    assert r.status_code == 200, r.text
    return parse(r.text)


def value(m: dict, family: str, sample: str | None = None, **labels: str) -> float:
    return m[family][(sample or family, tuple(sorted(labels.items())))]


async def play(ws_base: str, token: str, inputs: list[dict]) -> TrialClient:
    """Connect to one worker, have every input acknowledged; the socket stays open."""
    client = await TrialClient.connect(f"{ws_base}/ws/trial/{token}")
    for inp in inputs:
        ack = await client.act(inp, timeout=30)
        assert ack["accepted"], ack
    return client


@pytest.mark.postgresql
@pytest.mark.slow
def test_metrics_of_two_workers_add_up(tmp_path, pg_cluster):
    db_url = pg_cluster.new_database()
    port = consecutive_free_ports(2)
    bases = [f"http://127.0.0.1:{port + k}" for k in range(2)]
    log_path = tmp_path / "workers.log"
    env = {**os.environ, "SARTRUST_PROMETHEUS__TOKEN": TOKEN}
    with notify_socket() as (address, sock), open(log_path, "wb") as log:
        supervisor = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--workers", "2", "--port", str(port),
             "--db", db_url, "--log-level", "warning"],
            cwd=REPO, stdout=log, stderr=log, env={**env, "NOTIFY_SOCKET": address},
        )  # fmt: skip
        try:
            wait_ready(sock, supervisor, 120, log_path, count=2)
            # one study participant (a database count: the same for both workers)
            r = httpx.post(f"{bases[1]}/study", data=AGREE, follow_redirects=True)
            assert "/p/" in str(r.url)
            tokens = [demo_trial(base, seed=k) for k, base in enumerate(bases)]

            async def run() -> tuple[list[dict], dict, dict]:
                # three acknowledged inputs on worker 0's trial, two on worker 1's
                clients = [
                    await play(bases[0].replace("http", "ws"), tokens[0], INPUTS),
                    await play(bases[1].replace("http", "ws"), tokens[1], INPUTS[:2]),
                ]
                try:
                    own = [await asyncio.to_thread(scrape, b, scope="worker") for b in bases]
                    merged = await asyncio.to_thread(scrape, bases[0])
                    again = await asyncio.to_thread(scrape, bases[1])
                    return own, merged, again
                finally:
                    for c in clients:
                        await c.close()

            own, merged, again = asyncio.run(run())
        finally:
            supervisor.terminate()  # the workers stop cleanly with it
            try:
                supervisor.wait(60)
            except subprocess.TimeoutExpired:
                kill_tree(supervisor)
    ack = "sartrust_ack_latency_seconds"
    # each worker's own: its trial, its acks, its name
    assert [check_histogram(m[ack], ack) for m in own] == [3, 2]
    for m in own:
        assert value(m, "sartrust_live_trials", status="running") == 1
        assert len(m["sartrust_info"]) == 1
        assert "sartrust_workers" not in m
    names = [dict(next(iter(m["sartrust_info"]))[1])["worker"] for m in own]
    assert len(set(names)) == 2
    for m in (merged, again):  # either worker answers for both
        assert check_histogram(m[ack], ack) == 5
        for le in ("0.05", "0.1", "+Inf"):  # bucket by bucket, the sum of the two
            total = sum(value(o, ack, f"{ack}_bucket", le=le) for o in own)
            assert value(m, ack, f"{ack}_bucket", le=le) == total
        assert value(m, "sartrust_live_trials", status="running") == 2
        assert value(m, "sartrust_workers", state="up") == 2
        assert value(m, "sartrust_workers", state="down") == 0
        assert sum(m["sartrust_participants"].values()) == 1  # not counted twice
        assert {dict(labels)["worker"] for _, labels in m["sartrust_info"]} == set(names)
        cpu = {dict(labels)["worker"] for _, labels in m["process_cpu_seconds"]}
        assert cpu == set(names)  # the process collector's, one per worker
        # counters only grow: the merged count is at least the workers' earlier counts
        ticks = value(m, "sartrust_ticks", "sartrust_ticks_total")
        assert ticks >= sum(value(o, "sartrust_ticks", "sartrust_ticks_total") for o in own)
        lateness = check_histogram(
            m["sartrust_tick_lateness_seconds"], "sartrust_tick_lateness_seconds"
        )
        assert lateness + value(m, "sartrust_early_ticks", "sartrust_early_ticks_total") == ticks


def test_a_peer_that_does_not_answer_is_counted_down():
    own = (
        "# HELP sartrust_info x\n# TYPE sartrust_info gauge\n"
        'sartrust_info{worker="a"} 1.0\n'
        "# HELP sartrust_ticks_total x\n# TYPE sartrust_ticks_total counter\nsartrust_ticks_total 7.0\n"
    )
    peer = own.replace('"a"', '"b"').replace("7.0", "5.0")
    m = parse(merge(own, {"http://127.0.0.1:1": None, "http://127.0.0.1:2": peer}).decode())
    assert value(m, "sartrust_ticks", "sartrust_ticks_total") == 12
    assert value(m, "sartrust_workers", state="up") == 2
    assert value(m, "sartrust_workers", state="down") == 1
    assert {dict(labels)["worker"] for _, labels in m["sartrust_info"]} == {"a", "b"}
