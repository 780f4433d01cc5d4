"""One open websocket of a trial room, and the close codes the live server uses.

A :class:`Connection` has an outbox drained by its own sender task, so a room never awaits a
slow client: it queues text and goes on with the tick.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from typing import TYPE_CHECKING

from app.live.metrics import LiveMetrics

if TYPE_CHECKING:
    from starlette.websockets import WebSocket

#: close codes
CLOSE_UNKNOWN = 4404
CLOSE_TRIAL_CLOSED = 4410
CLOSE_TOO_MANY = 4429
CLOSE_BACKLOG = 4408
CLOSE_SERVER_ERROR = 1011
CLOSE_GOING_AWAY = 1001


class Connection:
    """One open websocket of a room, with an outbox drained by its own sender task."""

    MAX_BACKLOG = 4096  # messages; a 10 Hz trial sends ~10 a second

    def __init__(self, websocket: WebSocket, metrics: LiveMetrics) -> None:
        self.websocket = websocket
        self.metrics = metrics
        self._outbox: asyncio.Queue[tuple[str | None, float | None]] = asyncio.Queue()
        self.closed = False
        self.close_code: int | None = None

    def send(self, text: str, tick_start: float | None = None) -> None:
        """Queue ``text``; ``tick_start`` (loop time) marks an ack whose latency is measured."""
        if self.closed:
            return
        if self._outbox.qsize() >= self.MAX_BACKLOG:
            # a client that does not read: drop it; it reconnects and gets a fresh state
            self.close(CLOSE_BACKLOG)
            return
        self._outbox.put_nowait((text, tick_start))

    def close(self, code: int = 1000) -> None:
        if not self.closed:
            self.closed = True
            self.close_code = code
            self._outbox.put_nowait((None, None))

    async def run_sender(self) -> None:
        ws = self.websocket
        try:
            while True:
                text, tick_start = await self._outbox.get()
                if text is None:
                    break
                await ws.send_text(text)
                if tick_start is not None:
                    self.metrics.ack_latency.add(time.monotonic() - tick_start)
        except Exception:
            self.closed = True
            return
        with contextlib.suppress(Exception):
            await ws.close(self.close_code or 1000)


__all__ = [
    "CLOSE_BACKLOG",
    "CLOSE_GOING_AWAY",
    "CLOSE_SERVER_ERROR",
    "CLOSE_TOO_MANY",
    "CLOSE_TRIAL_CLOSED",
    "CLOSE_UNKNOWN",
    "Connection",
]
