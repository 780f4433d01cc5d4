"""One login holds a bounded number of live views (server-sent event streams) at once, and a
view closed by its browser frees its place (a real server: the close reaches it)."""

from __future__ import annotations

import time
import urllib.error

import pytest

from tests.live.server_process import ServerProcess

EMAIL, PASSWORD = "lead@lab.example", "correct horse battery"


@pytest.mark.slow
def test_a_login_holds_at_most_its_streams_then_429_until_one_closes(tmp_path):
    server = ServerProcess(
        f"sqlite:///{tmp_path / 'streams.sqlite'}",
        tmp_path / "server.log",
        env={"SARTRUST_CONSOLE_STREAMS_PER_LOGIN": "2"},
    )
    server.add_experimenter(EMAIL, PASSWORD)
    server.start(timeout=120)
    try:
        server.login(EMAIL, PASSWORD)
        url = server.base + "/console/api/studies/1/events"
        opened = [server._opener.open(url, timeout=30) for _ in range(2)]
        assert all(r.status == 200 for r in opened)
        try:
            server._opener.open(url, timeout=30)
            raise AssertionError("a third stream was accepted")
        except urllib.error.HTTPError as exc:
            assert exc.code == 429 and exc.headers["Retry-After"] == "5"
        for r in opened:
            r.close()
        # their places come free once the server has seen them go (its next push fails)
        for _ in range(300):
            try:
                with server._opener.open(url, timeout=30) as again:
                    assert again.status == 200
                    break
            except urllib.error.HTTPError as exc:
                assert exc.code == 429
                time.sleep(0.2)
        else:
            raise AssertionError("the closed streams never freed their places")
    finally:
        server.stop()
