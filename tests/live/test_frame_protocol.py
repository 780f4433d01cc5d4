"""The server's websocket protocol writes a text message as one frame straight to the socket
(``app/live/rooms/wire.py``): the bytes ``websockets`` would write, received whole and in order
by a real client, mixed with the ASGI sends of a slow reader, and not written once the socket
closes."""

from __future__ import annotations

import asyncio
import logging
import socket
import threading
from collections.abc import Callable, Iterator

import pytest
import uvicorn
from starlette.applications import Starlette
from starlette.routing import WebSocketRoute
from starlette.websockets import WebSocket
from websockets.frames import Frame, Opcode
from websockets.sync.client import connect

from app.live.metrics import LiveMetrics
from app.live.rooms.connection import WRITE_TEXT, Connection
from app.live.rooms.wire import FrameProtocol, text_frame

LOGGER = "app.live.rooms.connection"


@pytest.mark.parametrize("n", [0, 1, 125, 126, 127, 1000, 65535, 65536, 70000])
def test_a_frame_is_the_bytes_websockets_writes(n):
    data = ("é" * n).encode()[:n]  # a byte length of n (a cut multi-byte char is fine here)
    assert text_frame(data) == Frame(Opcode.TEXT, data).serialize(mask=False)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Served:
    """uvicorn with :class:`FrameProtocol` in a thread; its one route wraps the websocket in a
    :class:`Connection`, runs ``body(ws, conn)``, then closes it and waits for its sender."""

    def __init__(self, body: Callable[[WebSocket, Connection], object]) -> None:
        self.body = body
        self.connection: Connection | None = None
        self.error: BaseException | None = None
        self.ended = threading.Event()
        self.port = _free_port()

        async def endpoint(ws: WebSocket) -> None:
            await ws.accept()
            conn = Connection(ws, LiveMetrics())
            self.connection = conn
            sender = asyncio.get_running_loop().create_task(conn.run_sender())
            await asyncio.sleep(0)  # the sender waits on its outbox: sends go at once
            try:
                await self.body(ws, conn)  # type: ignore[misc]
            except BaseException as exc:  # reported by the test
                self.error = exc
            conn.close()
            await sender
            self.ended.set()

        app = Starlette(routes=[WebSocketRoute("/ws", endpoint)])
        config = uvicorn.Config(
            app,
            host="127.0.0.1",
            port=self.port,
            log_level="warning",
            ws=FrameProtocol,
            ws_per_message_deflate=False,
        )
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


TEXTS = ["tick", "ünïcödé ✓ " * 20, "x" * 125, "y" * 126, "z" * 65536, '{"v":1}']


def test_direct_frames_arrive_whole_and_in_order(served):
    results: list[bool] = []

    async def body(ws: WebSocket, conn: Connection) -> None:
        write = ws.scope["extensions"][WRITE_TEXT]
        for text in TEXTS:
            results.append(write(text))
            await asyncio.sleep(0)
        for text in TEXTS:
            conn.send(text)  # the sender is idle and nothing queued: written at once
            await asyncio.sleep(0.01)

    with served(body) as s, connect(f"ws://127.0.0.1:{s.port}/ws", max_size=None) as client:
        got = [client.recv(timeout=60) for _ in range(2 * len(TEXTS))]
        assert s.ended.wait(60)
    assert s.error is None
    assert results == [True] * len(TEXTS)
    assert got == TEXTS + TEXTS
    assert s.connection is not None and s.connection.metrics.suspended_writes == 0


def test_a_slow_reader_gets_every_message_in_order(served):
    """Bursts larger than the socket's buffers: some writes suspend and the messages after them
    go through the outbox and ASGI, between direct writes."""
    n = 3000

    async def body(ws: WebSocket, conn: Connection) -> None:
        for i in range(n):
            conn.send(f"{i:05d}" + "p" * 2000)
            if i % 100 == 99:
                await asyncio.sleep(0.005)

    with served(body) as s, connect(f"ws://127.0.0.1:{s.port}/ws", max_size=None) as client:
        got = []
        for _ in range(n):
            got.append(client.recv(timeout=60))
            if len(got) % 500 == 0:
                threading.Event().wait(0.2)  # the reader lags
        assert s.ended.wait(60)
    assert s.error is None
    assert [int(t[:5]) for t in got] == list(range(n))
    assert s.connection is not None and s.connection.metrics.suspended_writes > 0


def test_nothing_is_written_once_the_client_has_closed(served, caplog):
    seen: list[bool] = []
    closed = threading.Event()

    async def body(ws: WebSocket, conn: Connection) -> None:
        write = ws.scope["extensions"][WRITE_TEXT]
        seen.append(write("before"))
        while not closed.is_set():
            await asyncio.sleep(0.01)
        while (await ws.receive())["type"] != "websocket.disconnect":
            pass
        seen.append(write("after"))
        conn.send("after, through the connection")  # dropped: no error

    with caplog.at_level(logging.DEBUG, logger=LOGGER), served(body) as s:
        with connect(f"ws://127.0.0.1:{s.port}/ws") as client:
            assert client.recv(timeout=60) == "before"
        closed.set()
        assert s.ended.wait(60)
    assert s.error is None
    assert seen == [True, False]
    errors = [r for r in caplog.records if r.name == LOGGER and r.levelno >= logging.WARNING]
    assert not errors, [r.getMessage() for r in errors]


def test_several_messages_in_one_write_arrive_as_frames_in_order(served):
    results: list[bool] = []

    async def body(ws: WebSocket, conn: Connection) -> None:
        results.append(ws.scope["extensions"][WRITE_TEXT](*TEXTS))

    with served(body) as s, connect(f"ws://127.0.0.1:{s.port}/ws", max_size=None) as client:
        got = [client.recv(timeout=60) for _ in TEXTS]
        assert s.ended.wait(60)
    assert s.error is None
    assert results == [True]
    assert got == TEXTS


def test_batches_reach_a_slow_reader_in_order_with_every_ack_measured(served):
    """An ack, its tick and an end message per batch: written at once while the socket takes
    them, through the outbox once a write suspends; in order, each ack's latency counted."""
    n = 1500

    async def body(ws: WebSocket, conn: Connection) -> None:
        for i in range(n):
            start = asyncio.get_running_loop().time()
            texts = [f"{i:05d}a", f"{i:05d}b" + "p" * 8000, f"{i:05d}c"]
            conn.send_batch(texts, 1, start)
            if i % 100 == 99:
                await asyncio.sleep(0.005)

    with served(body) as s, connect(f"ws://127.0.0.1:{s.port}/ws", max_size=None) as client:
        got = []
        for _ in range(3 * n):
            got.append(client.recv(timeout=60)[:6])
            if len(got) % 300 == 0:
                threading.Event().wait(0.2)  # the reader lags
        assert s.ended.wait(60)
    assert s.error is None
    assert got == [f"{i:05d}{c}" for i in range(n) for c in "abc"]
    conn = s.connection
    assert conn is not None and conn.metrics.suspended_writes > 0
    assert conn.metrics.ack_latency.count == n


def test_sartrust_serve_runs_the_frame_protocol():
    """`sartrust serve`'s uvicorn configuration selects FrameProtocol (the tests above find its
    direct write in a real connection's scope, so the installed uvicorn has what it reads)."""
    from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

    from app.live.cli import server_config
    from app.web.config import Settings

    config = server_config(object(), Settings(), "127.0.0.1", 0, "warning")
    assert config.ws is FrameProtocol
    assert config.ws_per_message_deflate is False
    assert issubclass(FrameProtocol, WebSocketsSansIOProtocol)
