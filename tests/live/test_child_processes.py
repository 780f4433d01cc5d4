"""The server's child processes (the writer, the model-fit worker) with a real ``sartrust serve``:
none outlives a SIGKILLed server, and a SIGTERM to the whole process group (systemd's default)
still ends with everything the server committed or acknowledged durable."""

from __future__ import annotations

import asyncio
import re
import signal
import time
from pathlib import Path

import httpx
import psutil
import pytest

from app.live.client import TrialClient
from tests.admission import AGREE
from tests.live.conftest import rows
from tests.live.server_process import ServerProcess

pytestmark = pytest.mark.slow


def open_practice(server: ServerProcess) -> None:
    """A participant consents and reads the instructions: their practice game's page starts the
    fit worker (its fit follows the practice)."""
    with httpx.Client(base_url=server.base, timeout=30.0, follow_redirects=True) as client:
        page = client.get("/study")
        action = re.search(r'<form method="post" action="([^"]+)"', page.text).group(1)
        page = client.post(action.replace("&amp;", "&"), data=AGREE)
        assert page.url.path.endswith("/instructions")
        page = client.post(page.url.path, data={})
        assert page.status_code == 200 and page.url.path.endswith("/practice"), page.url


def spawned(proc: psutil.Process) -> list[psutil.Process]:
    """``proc``'s multiprocessing children (the writer and the fit worker)."""
    return [
        child
        for child in proc.children(recursive=True)
        if "--multiprocessing-fork" in child.cmdline()
    ]


def test_a_sigkilled_server_leaves_no_child_process(tmp_path):
    server = ServerProcess(f"sqlite:///{tmp_path / 'db.sqlite'}", tmp_path / "server.log")
    server.start()
    try:
        open_practice(server)
        # the pool starts its worker within the request, before the page is answered
        children = psutil.Process(server.proc.pid).children(recursive=True)
        assert len(spawned(psutil.Process(server.proc.pid))) == 2  # writer and fit worker
        server.kill()
        _, alive = psutil.wait_procs(children, timeout=10)
        alive = [p for p in alive if p.status() != psutil.STATUS_ZOMBIE]
        assert alive == [], [p.cmdline() for p in alive]
    finally:
        server.stop()
        for child in children:  # were the test to fail, nothing of it stays behind
            if child.is_running():
                child.kill()


def test_a_sigterm_to_the_process_group_loses_nothing_acknowledged(tmp_path, db_url):
    # slow syncs: a commit is always under way when the signal comes (the writer process must
    # still be there to finish it and the server's last ones)
    env = {"SARTRUST_LIVE__DISK_SYNC_DELAY": "0.3"}
    log = tmp_path / "server.log"
    server = ServerProcess(db_url, log, "--time-scale", "5", env=env, process_group=True)
    server.start()
    try:
        token = server.new_trial(seed=5)

        async def play() -> dict[int, dict]:
            client = await TrialClient.connect(f"{server.ws_base}/ws/trial/{token}")
            await client.act({"kind": "inquire", "robot": "R1"}, timeout=20)
            await client.act({"kind": "move", "target": 1}, timeout=20)
            for _ in range(3):  # in flight when the signal comes: acked or not, never lost
                await client.send_input({"kind": "inquire", "robot": "R2"})
            server.signal_group(signal.SIGTERM)
            await client.wait_for(lambda c: c.closed.is_set(), timeout=30)
            await client.close()
            return client.acks

        acks = asyncio.run(play())
        assert server.proc.wait(30) in (0, -signal.SIGTERM)  # uvicorn re-raises the signal
    finally:
        server.stop()
    assert "writer process is gone" not in log.read_text()
    ((trial_id, status),) = rows(db_url, "select id, status from trials where token = :t", t=token)
    assert status == "paused"  # the server's last write of the trial is there
    logged = dict(
        rows(db_url, "select seq, tick from trial_inputs where trial_id = :i", i=trial_id)
    )
    assert len(acks) >= 2
    for seq, ack in acks.items():  # every acknowledged input is there, at the tick its ack named
        assert logged[seq] == ack["tick"]


@pytest.mark.postgresql
def test_the_workers_of_a_sigkilled_supervisor_stop_cleanly(tmp_path, pg_cluster):
    """``sartrust serve --workers 2``: the supervisor SIGKILLed, each worker gets a SIGTERM from
    the kernel and stops as on any SIGTERM, leaving no process and no heartbeat behind."""
    import os
    import subprocess
    import sys

    from tests.live.server_process import REPO, consecutive_free_ports, notify_socket, wait_ready

    db_url = pg_cluster.new_database()
    port = consecutive_free_ports(2)
    log_path = tmp_path / "workers.log"
    with notify_socket() as (address, sock), open(log_path, "wb") as log:
        supervisor = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--workers", "2", "--port", str(port),
             "--db", db_url, "--log-level", "warning"],
            cwd=REPO, stdout=log, stderr=log, env={**os.environ, "NOTIFY_SOCKET": address},
        )  # fmt: skip
        children: list[psutil.Process] = []
        try:
            wait_ready(sock, supervisor, 120, log_path, count=2)  # each worker listens
            children = psutil.Process(supervisor.pid).children(recursive=True)
            workers = [c for c in children if "--hosting" in c.cmdline()]
            assert len(workers) == 2
            assert len(rows(db_url, "select name from live_workers")) == 2
            supervisor.kill()
            supervisor.wait(10)
            _, alive = psutil.wait_procs(children, timeout=60)
            alive = [p for p in alive if p.status() != psutil.STATUS_ZOMBIE]
            assert alive == [], [p.cmdline() for p in alive]
        finally:
            for child in children:
                if child.is_running():
                    child.kill()
            if supervisor.poll() is None:
                supervisor.kill()
                supervisor.wait(10)
    assert rows(db_url, "select count(*) from live_workers") == [(0,)]  # they left cleanly


def _received(server_port: int, client_port: int) -> bool:
    """Whether the server has read everything sent on the loopback connection from
    ``client_port`` (its receive queue in /proc/net/tcp is empty)."""
    local, remote = f"0100007F:{server_port:04X}", f"0100007F:{client_port:04X}"
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[1] == local and fields[2] == remote:
            return int(fields[4].split(":")[1], 16) == 0
    return False


def test_a_fit_under_way_at_a_group_sigterm_ends_and_its_page_is_saved(tmp_path):
    """The trust survey's grounding fit is in the worker when systemd (say) sends SIGTERM to
    the process group: the fit goes on, the participant's answers are saved, the page moves on.
    The worker is held stopped (SIGSTOP) until the signal has been sent, so the fit cannot have
    ended before it."""
    import socket

    from app.bots.participant import BotParticipant

    db_url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    server = ServerProcess(db_url, tmp_path / "server.log", "--time-scale", "100",
                           process_group=True).start()  # fmt: skip
    try:
        with httpx.Client(base_url=server.base, timeout=30.0, follow_redirects=True) as client:
            page = client.get("/study")
            action = re.search(r'<form method="post" action="([^"]+)"', page.text).group(1)
            page = client.post(action.replace("&amp;", "&"), data=AGREE)
            page = client.post(page.url.path, data={})  # the practice game's page
            attrs = dict(re.findall(r'data-([a-z-]+)="([^"]*)"', page.text))
            code = page.url.path.split("/")[2]
            play = {**attrs, "study-page": "practice"}
            asyncio.run(BotParticipant(server.base, seed=3)._play(play))
            page = client.get(f"/p/{code}")
            page = client.post(page.url.path, data={"choice": "done"})
            survey = page.url.path
            assert survey.endswith("/trust_survey"), survey
        _writer, fitter = sorted(
            spawned(psutil.Process(server.proc.pid)), key=lambda p: p.create_time()
        )
        fitter.suspend()
        try:
            body = b"r1=8&r2=3"
            request = (
                f"POST {survey} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n"
                "Content-Type: application/x-www-form-urlencoded\r\n"
                f"Content-Length: {len(body)}\r\n\r\n"
            ).encode() + body
            sock = socket.create_connection(("127.0.0.1", server.port), timeout=60)
            sock.sendall(request)
            deadline = time.monotonic() + 30  # the server reads it at once; bounded all the same
            while not _received(server.port, sock.getsockname()[1]):
                assert time.monotonic() < deadline, "the server never read the request"
                time.sleep(0.05)
            server.signal_group(signal.SIGTERM)  # the fit is queued for the stopped worker
        finally:
            fitter.resume()
        with sock:
            status_line = sock.makefile("rb").readline()
        assert status_line.split()[1] == b"303", status_line  # saved: on to the next page
        assert server.proc.wait(30) in (0, -signal.SIGTERM)
    finally:
        server.stop()
    answers = dict(
        rows(db_url, "select item, value from survey_answers where item in ('r1', 'r2')")
    )
    assert answers == {"r1": "8", "r2": "3"}, answers
