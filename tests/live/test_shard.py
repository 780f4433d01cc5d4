"""Two workers on one PostgreSQL database behind the shipped HAProxy configuration: one is
killed with SIGKILL mid-trial, and the other resumes its trials with no acknowledged input lost."""

from __future__ import annotations

import asyncio
import os
from collections import defaultdict

import pytest

from app.live.client import ClientError, TrialClient
from tests.live.conftest import replayed_view, rows
from tests.live.server_process import ProxyProcess, ServerProcess, kill_tree

pytestmark = [pytest.mark.slow, pytest.mark.postgresql]

#: short leases so the takeover happens within seconds
LEASES = {
    "SARTRUST_HOSTING__LEASE_SECONDS": "3",
    "SARTRUST_HOSTING__RENEW_SECONDS": "0.5",
    "SARTRUST_HOSTING__FENCE_MARGIN": "1",
    "SARTRUST_HOSTING__SWEEP_SECONDS": "1",
}
INPUTS = [
    {"kind": "inquire", "robot": "R1"},
    {"kind": "instruct", "robot": "R2", "building": 2},
    {"kind": "inquire", "robot": "R2"},
]


@pytest.fixture
def proxy_or_skip():
    if not ProxyProcess.available():
        if os.environ.get("CI"):
            raise RuntimeError("haproxy is not installed; scripts/setup.sh --with-proxy")
        pytest.skip("haproxy is not installed (scripts/setup.sh --with-proxy)")


def hosts(db_url) -> dict[str, str]:
    """trial token -> the worker holding its lease"""
    return dict(
        rows(
            db_url,
            "select t.token, l.worker from trial_leases l join trials t on t.id = l.trial_id",
        )
    )


async def reconnect(client: TrialClient, timeout: float = 30.0) -> float:
    """Reconnect through the proxy until a worker serves the trial; the seconds it took."""
    loop = asyncio.get_running_loop()
    start = loop.time()
    while True:
        try:
            await client.reconnect(timeout=15)
            return loop.time() - start
        except (OSError, TimeoutError, ClientError, ConnectionError) as exc:
            if loop.time() - start > timeout:
                raise AssertionError(f"no worker took the trial over: {exc}") from exc
            client.errors.clear()
            await asyncio.sleep(0.2)


def test_sigkill_of_a_worker_hands_its_trials_to_the_other(tmp_path, pg_cluster, proxy_or_skip):
    db_url = pg_cluster.new_database()
    args = ("--hosting", "shared", "--time-scale", "5")
    a = ServerProcess(db_url, tmp_path / "a.log", *args, "--worker-name", "a", env=LEASES)
    b = ServerProcess(db_url, tmp_path / "b.log", *args, "--worker-name", "b", env=LEASES)
    a.start()
    b.start()
    proxy = ProxyProcess([f"127.0.0.1:{a.port}", f"127.0.0.1:{b.port}"], tmp_path / "proxy.log")
    try:
        proxy.start()

        async def scenario():
            clients: dict[str, TrialClient] = {}
            acked: dict[str, list[dict]] = defaultdict(list)
            # trials until each worker hosts at least two (the hash of the token decides)
            for seed in range(40):
                token = proxy.new_trial(seed=seed)
                client = await TrialClient.connect(f"{proxy.ws_base}/ws/trial/{token}")
                clients[token] = client
                acked[token].append(await client.act(INPUTS[0], timeout=15))
                held = hosts(db_url)
                if len(clients) >= 4 and all(
                    sum(1 for t in clients if held.get(t) == w) >= 2 for w in ("a", "b")
                ):
                    break
            held = hosts(db_url)
            assert {held[t] for t in clients} == {"a", "b"}, held
            for token, client in clients.items():
                for inp in INPUTS[1:]:
                    acked[token].append(await client.act(inp, timeout=15))
            # one more input each, in flight when the worker dies: acked later or never, but
            # never lost once acked
            in_flight = {
                t: await c.send_input({"kind": "move", "target": 1}) for t, c in clients.items()
            }
            kill_tree(a.proc)
            moved = [t for t in clients if held[t] == "a"]
            stayed = [t for t in clients if held[t] == "b"]
            took = {}
            for token in moved:
                client = clients[token]
                await client.wait_for(lambda c: c.closed.is_set(), timeout=15)
                took[token] = await reconnect(client)
                state = (client.tick, dict(client.view))
                acked[token].append(await client.wait_ack(in_flight[token], timeout=15))
                acked[token].append(
                    await client.act({"kind": "inquire", "robot": "R1"}, timeout=15)
                )
                took[token] = (took[token], state)
            for token in stayed:  # the other worker's trials never stopped
                client = clients[token]
                assert not client.closed.is_set()
                acked[token].append(await client.wait_ack(in_flight[token], timeout=15))
                acked[token].append(
                    await client.act({"kind": "inquire", "robot": "R1"}, timeout=15)
                )
            for client in clients.values():
                await client.close()
            return moved, stayed, acked, took

        moved, stayed, acked, took = asyncio.run(scenario())
    finally:
        proxy.stop()
        b.stop()
        a.stop()
    assert moved and stayed
    assert set(hosts(db_url).values()) <= {"b"}  # every lease is the survivor's now
    for token, acks in acked.items():
        ((trial_id, seed),) = rows(db_url, "select id, seed from trials where token = :t", t=token)
        logged = dict(
            rows(
                db_url,
                "select seq, tick from trial_inputs where trial_id = :i and seq is not null",
                i=trial_id,
            )
        )
        for ack in acks:  # every acknowledged input is in the log, at the tick its ack named
            assert logged[ack["seq"]] == ack["tick"], (token, ack)
        keys = rows(
            db_url, "select tick, position from relational_events where trial_id = :i", i=trial_id
        )
        assert len(keys) == len(set(keys))  # nothing logged twice
        seqs = rows(
            db_url,
            "select seq from trial_inputs where trial_id = :i and seq is not null",
            i=trial_id,
        )
        assert len(seqs) == len(set(seqs))
    for token in moved:
        ((trial_id, seed),) = rows(db_url, "select id, seed from trials where token = :t", t=token)
        _, (tick, view) = took[token]
        # the new host serves exactly the committed trial, replayed from the log
        assert view == replayed_view(db_url, trial_id, seed, tick)
        transitions = rows(
            db_url,
            "select from_status, to_status, reason from trial_transitions where trial_id = :i order by id",
            i=trial_id,
        )
        assert ("running", "paused", "host lost") in transitions
        assert transitions[-1][1] in ("running", "paused")


def _two_free_ports() -> int:
    import socket

    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        try:
            with socket.socket() as s:
                s.bind(("127.0.0.1", port + 1))
            return port
        except OSError:
            continue
    raise RuntimeError("no two consecutive free ports")


def test_serve_workers_starts_supervises_and_stops_its_workers(tmp_path, pg_cluster):
    import signal
    import subprocess
    import sys
    import time
    import urllib.request

    import psutil

    from tests.live.server_process import REPO

    db_url = pg_cluster.new_database()
    port = _two_free_ports()
    log = open(tmp_path / "workers.log", "wb")  # noqa: SIM115
    parent = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--workers", "2", "--port", str(port),
         "--db", db_url, "--log-level", "warning"],
        cwd=REPO, stdout=log, stderr=log, env={**os.environ, **LEASES},
    )  # fmt: skip

    def ready(p: int) -> bool:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{p}/api/health/ready", timeout=2) as r:
                return r.status == 200
        except OSError:
            return False

    def wait(predicate, timeout=60.0):
        deadline = time.monotonic() + timeout
        while not predicate():
            assert parent.poll() is None, (tmp_path / "workers.log").read_text()[-2000:]
            assert time.monotonic() < deadline, (tmp_path / "workers.log").read_text()[-2000:]
            time.sleep(0.2)

    try:
        wait(lambda: ready(port) and ready(port + 1))
        names = {r[0] for r in rows(db_url, "select name from live_workers")}
        assert len(names) == 2 and all(n.endswith((f":{port}", f":{port + 1}")) for n in names)
        # a worker that dies is started again by the supervisor (after its minimum uptime)
        time.sleep(5)
        (first, *_) = [c for c in psutil.Process(parent.pid).children() if str(port) in c.cmdline()]
        first.kill()
        wait(lambda: not ready(port), timeout=20)
        wait(lambda: ready(port))
        assert {r[0] for r in rows(db_url, "select name from live_workers")} == names
    finally:
        children = psutil.Process(parent.pid).children(recursive=True)
        parent.send_signal(signal.SIGTERM)
        parent.wait(60)
        log.close()
        _, alive = psutil.wait_procs(children, timeout=20)
        for proc in alive:
            proc.kill()
    assert parent.returncode == 0
    assert not alive  # SIGTERM stopped every worker
    assert rows(db_url, "select count(*) from live_workers") == [(0,)]  # they left cleanly
