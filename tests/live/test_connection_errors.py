"""A websocket's sender that fails other than by its client going away says so in the log
(with the traceback) and ends that connection; a client gone is no error."""

from __future__ import annotations

import asyncio
import logging
import socket
import threading
from collections.abc import Iterator

import pytest
import uvicorn
from starlette.applications import Starlette
from starlette.routing import WebSocketRoute
from starlette.websockets import WebSocket
from websockets.sync.client import connect

from app.live.metrics import LiveMetrics
from app.live.rooms.connection import Connection

LOGGER = "app.live.rooms.connection"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Served:
    """A real uvicorn server in a thread whose one websocket route sends ``texts`` through a
    :class:`Connection`; ``connection`` is that connection once its sender has ended."""

    def __init__(self, texts: list[str]) -> None:
        self.texts = texts
        self.connection: Connection | None = None
        self.ended = threading.Event()
        self.port = _free_port()

        async def endpoint(ws: WebSocket) -> None:
            await ws.accept()
            conn = Connection(ws, LiveMetrics())
            sender = asyncio.get_running_loop().create_task(conn.run_sender())
            for text in self.texts:
                conn.send(text)
            conn.close()
            await sender
            self.connection = conn
            self.ended.set()

        app = Starlette(routes=[WebSocketRoute("/ws", endpoint)])
        config = uvicorn.Config(app, host="127.0.0.1", port=self.port, log_level="warning")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> _Served:
        self.thread.start()
        for _ in range(600):  # until it listens (bounded only for a failing start)
            if self.server.started:
                return self
            self.ended.wait(0.05)
        raise RuntimeError("the server did not start")

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(30)


@pytest.fixture
def served() -> Iterator[type[_Served]]:
    yield _Served


def test_a_sender_that_fails_is_logged_with_its_traceback(served, caplog):
    # a lone surrogate cannot be sent as UTF-8: the server's websocket raises on encoding it
    texts = ["fine", "\ud800", "never"]
    with (
        caplog.at_level(logging.DEBUG, logger=LOGGER),
        served(texts) as s,
        connect(f"ws://127.0.0.1:{s.port}/ws") as client,
    ):
        assert client.recv(timeout=60) == "fine"
        assert s.ended.wait(60)
    assert s.connection is not None and s.connection.closed
    failures = [r for r in caplog.records if r.name == LOGGER and r.levelno == logging.ERROR]
    assert len(failures) == 1, [r.getMessage() for r in caplog.records]
    assert "the sender of a websocket failed" in failures[0].getMessage()
    assert failures[0].exc_info is not None
    assert isinstance(failures[0].exc_info[1], UnicodeEncodeError)


def test_a_client_gone_is_not_an_error(served, caplog):
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        texts = ["x" * 1000] * 2000  # more than the socket's buffers hold once the client left
        with served(texts) as s, connect(f"ws://127.0.0.1:{s.port}/ws") as client:
            assert client.recv(timeout=60) == "x" * 1000
            client.socket.close()  # gone, without a closing handshake
            assert s.ended.wait(60)
    records = [r for r in caplog.records if r.name == LOGGER]
    assert s.connection is not None and s.connection.closed
    assert not [r for r in records if r.levelno >= logging.WARNING], [
        r.getMessage() for r in records
    ]
