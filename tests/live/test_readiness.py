"""``sartrust serve`` tells ``NOTIFY_SOCKET`` it is ready once it listens (sd_notify), and the
tests' server helper waits on that instead of asking the server until it answers."""

from __future__ import annotations

import logging
import signal
import socket
import urllib.request

import pytest

from app.live.hosting.readiness import notify
from tests.live.server_process import ServerProcess, notify_socket

pytestmark = pytest.mark.slow


def test_notify_sends_one_datagram_to_the_socket_named_and_nothing_without_one(monkeypatch):
    with notify_socket() as (address, sock):
        monkeypatch.setenv("NOTIFY_SOCKET", address)
        assert notify("READY=1")
        sock.settimeout(5)
        assert sock.recv(4096) == b"READY=1"
    monkeypatch.delenv("NOTIFY_SOCKET")
    assert not notify("READY=1")


def test_a_manager_gone_away_is_a_warning_not_a_failure(monkeypatch, caplog):
    with notify_socket() as (address, _):
        pass  # closed: nobody listens there any more
    monkeypatch.setenv("NOTIFY_SOCKET", address)
    with caplog.at_level(logging.WARNING, logger="app.live.hosting.readiness"):
        assert not notify("STOPPING=1")
    assert "STOPPING=1" in caplog.text


def test_a_ready_server_answers_at_once(tmp_path):
    server = ServerProcess(f"sqlite:///{tmp_path / 'db.sqlite'}", tmp_path / "server.log")
    server.start()
    try:  # one request, no retry: READY=1 came after the socket listened
        with urllib.request.urlopen(server.base + "/api/health", timeout=10) as r:
            assert r.status == 200
    finally:
        server.stop()
    assert server.proc.returncode in (0, -signal.SIGTERM)


def test_a_server_that_cannot_listen_is_reported_at_once_not_after_the_timeout(tmp_path):
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    try:
        server = ServerProcess(f"sqlite:///{tmp_path / 'db.sqlite'}", tmp_path / "server.log")
        server.port = taken.getsockname()[1]
        with pytest.raises(RuntimeError, match="server exited"):  # not the TimeoutError
            server.start(timeout=600)
        assert server.proc.returncode not in (None, 0)
    finally:
        taken.close()
