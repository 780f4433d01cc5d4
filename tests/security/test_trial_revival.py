"""A trial stopped by a storage failure resumes on its own once writes succeed again.

A real server process (uvicorn, the writer in its own process), real websockets: the disk under
its SQLite file fills up (a 4 MiB tmpfs; root only) mid-trial, then space returns; or the
writer process alone is SIGKILLed. Either way the participant's socket is closed, reconnects
(refused with close 1013 while the database still refuses writes), gets the trial back at its
last committed tick and plays on, without a restart; every input acked before is in the log
with the same tick and answer, and the inputs sent but not acked are applied once.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import time

import psutil
import pytest
from websockets.exceptions import ConnectionClosed

from app.live.client import ClientError, TrialClient
from tests.live.server_process import ServerProcess
from tests.live.test_restart import rows
from tests.security.conftest import fill_disk

pytestmark = pytest.mark.slow

MOVES = [
    {"kind": "inquire", "robot": "R1"},
    {"kind": "instruct", "robot": "R2", "building": 2},
    {"kind": "move", "target": 1},
    {"kind": "inquire", "robot": "R2"},
]


def logged(db_url: str, token: str) -> dict[int, tuple]:
    return {
        seq: (tick, bool(accepted))
        for seq, tick, accepted in rows(
            db_url,
            "select i.seq, i.tick, i.accepted from trial_inputs i join trials t "
            "on t.id = i.trial_id where t.token = :t and i.seq is not null",
            t=token,
        )
    }


def transitions(db_url: str, token: str) -> list[tuple]:
    return rows(
        db_url,
        "select r.from_status, r.to_status, r.reason from trial_transitions r join trials t "
        "on t.id = r.trial_id where t.token = :t order by r.id",
        t=token,
    )


async def play(client: TrialClient, n: int) -> None:
    for i in range(n):
        await client.act(MOVES[i % len(MOVES)], timeout=20)


async def until_stopped(client: TrialClient, timeout: float = 30) -> None:
    """Send inputs until the server stops the trial (close 1011); they stay unacked."""
    deadline = time.monotonic() + timeout
    while not client.closed.is_set():
        assert time.monotonic() < deadline, "the trial was not stopped"
        try:
            await client.send_input({"kind": "inquire", "robot": "R1"})
        except ConnectionClosed:  # closed while sending: the reader sees the close code
            await client.closed.wait()
            break
        await asyncio.sleep(0.05)
    assert client.close_code == 1011, client.close_code


def assert_nothing_acked_lost(client: TrialClient, db_url: str, token: str) -> None:
    found = logged(db_url, token)
    for seq, ack in client.acks.items():
        assert found.get(seq) == (ack["tick"], ack["accepted"]), (seq, ack, found.get(seq))


def assert_resumed_not_invalid(db_url: str, token: str) -> None:
    """Revived from the log, and the log was whole: nothing the stopped room still did in memory
    (its game ahead of the log) was written after the failure, so the replay matched."""
    found = transitions(db_url, token)
    assert "resumed after a storage failure" in [r for _, _, r in found], found
    assert all(to != "invalid" for _, to, _ in found), found


@pytest.fixture
def server(mount, tmp_path):
    servers: list[ServerProcess] = []

    def start(db_url: str) -> ServerProcess:
        server = ServerProcess(
            db_url, tmp_path / "server.log", env={"SARTRUST_LIVE__TIME_SCALE": "4"}
        ).start(timeout=60)
        servers.append(server)
        return server

    yield start
    for s in servers:
        for child in psutil.Process(s.proc.pid).children(recursive=True):
            child.kill()
        s.stop()


@pytest.mark.skipif(os.geteuid() != 0, reason="mounts a small tmpfs (root only)")
def test_full_disk_then_space_returns_the_trial_resumes_without_a_restart(mount, server):
    db_url = f"sqlite:///{mount / 'revive.sqlite'}"
    srv = server(db_url)
    token = srv.new_trial(seed=5)

    async def scenario() -> None:
        client = await TrialClient.connect(f"{srv.ws_base}/ws/trial/{token}")
        await play(client, 4)
        filler = fill_disk(mount)
        await until_stopped(client)
        # the database still refuses: a reconnect is refused for now (retry later), not for good
        with pytest.raises(TimeoutError):
            await client.reconnect_until_back(timeout=2)
        assert client.close_code == 1013
        stopped_at = client.tick
        filler.unlink()
        await client.reconnect_until_back(timeout=60)
        # back at the last committed checkpoint (trials.tick: at most checkpoint_ticks behind
        # what was shown, those ticks logged nothing), as after a restart
        assert client.status in ("running", "paused") and client.tick >= stopped_at - 10
        await client.wait_for(lambda c: not c._unacked, timeout=20)  # the re-sent ones
        await play(client, 3)  # and the trial goes on
        await client.wait_for(lambda c: c.tick > stopped_at + 5, timeout=20)
        await client.close()
        assert_nothing_acked_lost(client, db_url, token)
        assert len(client.acks) >= 8

    asyncio.run(scenario())
    assert srv.proc.poll() is None  # the same server process throughout
    assert_resumed_not_invalid(db_url, token)


def test_writer_process_killed_alone_the_trial_resumes(tmp_path, server):
    db_url = f"sqlite:///{tmp_path / 'writer.sqlite'}"
    srv = server(db_url)
    token = srv.new_trial(seed=6)

    def writer_process() -> psutil.Process:
        found = [
            c
            for c in psutil.Process(srv.proc.pid).children(recursive=True)
            if "_writer_process" in " ".join(c.cmdline()) or c.name() == "sartrust-writer"
        ]
        if not found:  # spawn children run multiprocessing's entry point: the writer is the one
            found = [  # holding the database file open
                c
                for c in psutil.Process(srv.proc.pid).children(recursive=True)
                if any(f.path.endswith("writer.sqlite") for f in c.open_files())
            ]
        assert len(found) == 1, found
        return found[0]

    stopped: list[bool] = []

    async def scenario() -> None:
        client = await TrialClient.connect(f"{srv.ws_base}/ws/trial/{token}")
        await play(client, 4)
        first = writer_process()
        first.send_signal(signal.SIGKILL)
        # a commit in flight fails and stops the trial (it then resumes); a writer killed
        # between commits is replaced before the next one and the trial never stops
        for _ in range(20):
            with contextlib.suppress(ConnectionError, ConnectionClosed, TimeoutError, ClientError):
                await client.act({"kind": "inquire", "robot": "R1"}, timeout=5)
            if client.closed.is_set():
                stopped.append(True)
                assert client.close_code == 1011, client.close_code
                await client.reconnect_until_back(timeout=60)
        await client.wait_for(lambda c: not c._unacked, timeout=20)
        tick = client.tick
        await play(client, 3)
        await client.wait_for(lambda c: c.tick > tick + 5, timeout=20)
        await client.close()
        assert_nothing_acked_lost(client, db_url, token)
        assert writer_process().pid != first.pid  # a new writer process took over

    asyncio.run(scenario())
    assert srv.proc.poll() is None
    found = transitions(db_url, token)
    assert all(to != "invalid" for _, to, _ in found), found
    if stopped:
        assert_resumed_not_invalid(db_url, token)
