"""A server stops while a console's live view (a server-sent event stream) is open: the
stream ends and the process exits, instead of waiting for the browser to go away."""

from __future__ import annotations

import signal
import subprocess

import pytest

from tests.live.server_process import ServerProcess

EMAIL, PASSWORD = "lead@lab.example", "correct horse battery"


@pytest.mark.slow
def test_a_stop_ends_an_open_live_view_and_the_server_exits(tmp_path):
    server = ServerProcess(f"sqlite:///{tmp_path / 'stop.sqlite'}", tmp_path / "server.log")
    server.add_experimenter(EMAIL, PASSWORD)
    server.start(timeout=120)
    stream = None
    try:
        server.login(EMAIL, PASSWORD)
        stream = server._opener.open(server.base + "/console/api/studies/1/events", timeout=30)
        assert stream.status == 200
        assert stream.readline().startswith(b"data: ")  # the view is live
        assert server.proc is not None
        server.proc.send_signal(signal.SIGTERM)
        try:  # without the fix the stop waits on the open stream for ever
            code = server.proc.wait(timeout=90)
        except subprocess.TimeoutExpired:
            raise AssertionError("the server did not stop while a live view was open") from None
        # uvicorn re-raises the signal once it has shut down
        assert code in (0, -signal.SIGTERM), (tmp_path / "server.log").read_text()[-2000:]
        rest = stream.read()  # the server ended the stream: what is left, then its end
        assert isinstance(rest, bytes)
    finally:
        if stream is not None:
            stream.close()
        server.stop()
