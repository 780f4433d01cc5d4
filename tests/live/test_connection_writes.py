"""A connection's writes: written at once from the tick when its sender is idle; when a write
suspends (the client's socket full), the messages after it wait, and all leave in order.

Over starlette's real ``WebSocket`` with an ASGI ``send`` this test holds back at will: a real
socket only fills after megabytes (the kernel grows its send buffer to 4 MB), minutes of ticks.
"""

from __future__ import annotations

import asyncio

from starlette.websockets import WebSocket

from app.live.metrics import LiveMetrics
from app.live.rooms.connection import Connection


class Channel:
    """An ASGI websocket channel: ``send`` waits while ``gate`` is clear; ``fail`` raises."""

    def __init__(self) -> None:
        self.sent: list[dict] = []
        self.gate = asyncio.Event()
        self.gate.set()
        self.fail: BaseException | None = None

    async def receive(self) -> dict:
        return {"type": "websocket.connect"}

    async def send(self, message: dict) -> None:
        await self.gate.wait()
        if self.fail is not None:
            raise self.fail
        self.sent.append(message)

    def texts(self) -> list[str]:
        return [m["text"] for m in self.sent if m["type"] == "websocket.send"]


async def started() -> tuple[Channel, Connection, asyncio.Task, LiveMetrics]:
    ch = Channel()
    ws = WebSocket({"type": "websocket", "path": "/ws", "headers": []}, ch.receive, ch.send)
    await ws.accept()
    metrics = LiveMetrics()
    conn = Connection(ws, metrics)
    sender = asyncio.create_task(conn.run_sender())
    await asyncio.sleep(0)  # the sender waits for its first message
    return ch, conn, sender, metrics


async def until(condition, limit: int = 1000) -> None:
    for _ in range(limit):
        if condition():
            return
        await asyncio.sleep(0)
    raise AssertionError("not reached")


def test_an_idle_connection_writes_at_once():
    async def run() -> None:
        ch, conn, sender, metrics = await started()
        conn.send("a")
        assert ch.texts() == ["a"]  # written before send() returned: no task woken
        conn.send("b", tick_start=0.0)
        assert ch.texts() == ["a", "b"]
        assert metrics.ack_latency.count == 1 and metrics.suspended_writes == 0
        conn.close()
        await asyncio.wait_for(sender, 5)
        assert ch.sent[-1]["type"] == "websocket.close"

    asyncio.run(run())


def test_a_write_that_suspends_keeps_the_order_of_what_follows():
    async def run() -> None:
        ch, conn, sender, metrics = await started()
        conn.send("1")
        ch.gate.clear()  # the client's socket is full
        conn.send("2")
        assert metrics.suspended_writes == 1 and ch.texts() == ["1"]
        for text in ("3", "4", "5"):
            conn.send(text, tick_start=0.0)
        await asyncio.sleep(0.01)
        assert ch.texts() == ["1"]  # nothing overtakes the suspended write
        ch.gate.set()
        await until(lambda: len(ch.texts()) == 5)
        assert ch.texts() == ["1", "2", "3", "4", "5"]
        assert metrics.ack_latency.count == 3
        conn.send("6")  # idle again: at once
        assert ch.texts()[-1] == "6"
        ch.gate.clear()
        conn.send("7")
        conn.close()  # closed while a write is suspended: it goes out, then the close
        ch.gate.set()
        await asyncio.wait_for(sender, 5)
        assert ch.texts() == ["1", "2", "3", "4", "5", "6", "7"]
        assert ch.sent[-1]["type"] == "websocket.close"

    asyncio.run(run())


def test_a_client_gone_mid_write_ends_the_connection_and_its_sender():
    async def run() -> None:
        ch, conn, sender, _ = await started()
        ch.fail = OSError("connection reset")
        conn.send("x")
        assert conn.closed
        await asyncio.wait_for(sender, 5)  # the sender ends too
        conn.send("y")  # ignored
        ch2, conn2, sender2, _ = await started()
        ch2.gate.clear()
        conn2.send("p")  # suspends
        ch2.fail = OSError("connection reset")
        ch2.gate.set()
        await until(lambda: conn2.closed)
        await asyncio.wait_for(sender2, 5)
        assert ch.texts() == [] and ch2.texts() == []

    asyncio.run(run())
