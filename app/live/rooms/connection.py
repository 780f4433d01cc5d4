"""One open websocket of a trial room, and the close codes the live server uses.

A :class:`Connection` has an outbox drained by its own sender task, so a room never awaits a
slow client: it queues text and goes on with the tick.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

from app.live.metrics import LiveMetrics

log = logging.getLogger(__name__)

#: what a send to a socket the client has gone from raises (expected: the reader sees it too)
_GONE: tuple[type[BaseException], ...] = (OSError, RuntimeError)
try:  # the names differ by websocket implementation; each is a disconnect
    from starlette.websockets import WebSocketDisconnect
    from websockets.exceptions import ConnectionClosed

    _GONE = (*_GONE, WebSocketDisconnect, ConnectionClosed)
except ImportError:  # pragma: no cover - both ship with the server's dependencies
    pass

if TYPE_CHECKING:
    from starlette.websockets import WebSocket

#: the ASGI scope extension of a server whose protocol writes a text frame directly
#: (:class:`app.live.rooms.wire.FrameProtocol`): ``write_text(*texts) -> bool`` (a frame each,
#: in one write), ``False`` when the ASGI send would not write at once (then the caller sends
#: through ASGI)
WRITE_TEXT = "sartrust.write_text"

#: close codes
CLOSE_UNKNOWN = 4404
CLOSE_TRIAL_CLOSED = 4410
CLOSE_TOO_MANY = 4429
CLOSE_BACKLOG = 4408
CLOSE_SERVER_ERROR = 1011
CLOSE_GOING_AWAY = 1001


class Sender(Protocol):
    """Where a room sends a participant's answers (a :class:`Connection`, or a stand-in)."""

    def send(self, text: str, tick_start: float | None = None) -> None: ...


class Connection:
    """One open websocket of a room, with an outbox drained by its own sender task.

    A message sent while the outbox is empty and nothing is being written is written at once,
    from the caller (a room's tick, on the event loop): the send coroutine is stepped by hand,
    and with the socket's buffer not full it finishes without suspending — the usual case, one
    tick message per connection and tick, so no task is woken for it. If it does suspend (the
    client reads slowly), a task finishes that write and the messages after it wait in the
    outbox. The outbox is a plain deque and the sender sleeps on one future at a time, woken
    only when the outbox goes from empty to not empty. Messages leave in the order sent.
    """

    MAX_BACKLOG = 4096  # messages; a 10 Hz trial sends ~10 a second

    def __init__(self, websocket: WebSocket, metrics: LiveMetrics) -> None:
        self.websocket = websocket
        self.metrics = metrics
        #: (text, start of the tick of an ack, when that ack was queued); None closes
        self._outbox: deque[tuple[str, float | None, float] | None] = deque()
        self._wake: asyncio.Future[None] | None = None
        #: a write begun at once that suspended, finishing in a task of its own
        self._writing: asyncio.Task[None] | None = None
        self.closed = False
        self.close_code: int | None = None
        extensions = getattr(websocket, "scope", {}).get("extensions") or {}
        self._write_text: Callable[..., bool] | None = extensions.get(WRITE_TEXT)

    def _put(self, item: tuple[str, float | None, float] | None) -> None:
        self._outbox.append(item)
        wake = self._wake
        if wake is not None:
            self._wake = None
            if not wake.done():
                wake.set_result(None)

    def send(self, text: str, tick_start: float | None = None) -> None:
        """Queue ``text``; ``tick_start`` (loop time) marks an ack whose latency is measured."""
        if self.closed:
            return
        if len(self._outbox) >= self.MAX_BACKLOG:
            # a client that does not read: drop it; it reconnects and gets a fresh state
            self.close(CLOSE_BACKLOG)
            return
        if not self._outbox and self._wake is not None and self._writing is None:
            self._write_now(text, tick_start)  # the sender is idle: no need to wake it
            return
        self._put((text, tick_start, 0.0 if tick_start is None else time.monotonic()))

    def send_batch(self, texts: list[str], acks: int, tick_start: float | None) -> None:
        """Queue ``texts`` in order, the first ``acks`` of them acks whose latency is measured
        from ``tick_start``. To an idle connection whose server writes frames directly they
        go in one write (one system call for an ack and its tick); else one :meth:`send` each.
        """
        write_text = self._write_text
        if (
            write_text is None
            or self.closed
            or self._outbox
            or self._wake is None
            or self._writing is not None
        ):
            for i, text in enumerate(texts):
                self.send(text, tick_start if i < acks else None)
            return
        queued = time.monotonic()
        try:
            written = write_text(*texts)
        except Exception:
            log.exception("a websocket send failed; closing this connection")
            self._gone(None)
            return
        if not written:
            for i, text in enumerate(texts):
                self.send(text, tick_start if i < acks else None)
            return
        for _ in range(acks):
            self._sent(tick_start, queued)

    def _write_now(self, text: str, tick_start: float | None) -> None:
        queued = 0.0 if tick_start is None else time.monotonic()
        write_text = self._write_text
        if write_text is not None:
            try:
                written = write_text(text)
            except Exception:
                log.exception("a websocket send failed; closing this connection")
                self._gone(None)
                return
            if written:
                self._sent(tick_start, queued)
                return
        coro = self.websocket.send_text(text)
        try:
            waiting = coro.send(None)
        except StopIteration:
            self._sent(tick_start, queued)
            return
        except _GONE as exc:
            self._gone(exc)
            return
        except Exception:
            log.exception("a websocket send failed; closing this connection")
            self._gone(None)
            return
        self.metrics.suspended_writes += 1
        self._writing = asyncio.get_running_loop().create_task(
            self._finish(coro, waiting, tick_start, queued)
        )

    async def _finish(
        self, coro: Any, waiting: Any, tick_start: float | None, queued: float
    ) -> None:
        """Drive a send coroutine that suspended on ``waiting`` to its end, as a task would."""
        try:
            while True:
                try:
                    if waiting is None:
                        await asyncio.sleep(0)
                    else:
                        await asyncio.shield(waiting)
                except BaseException:
                    if waiting is None or not waiting.done():  # this task was cancelled
                        coro.close()
                        raise
                    # the future failed: the coroutine gets its exception when resumed
                waiting = coro.send(None)
        except StopIteration:
            self._sent(tick_start, queued)
        except _GONE as exc:
            self._gone(exc)
        except Exception:
            log.exception("a websocket send failed; closing this connection")
            self._gone(None)
        finally:
            self._writing = None  # the sender, waiting for this task, goes on with the outbox

    def _sent(self, tick_start: float | None, queued: float) -> None:
        if tick_start is not None:
            now = time.monotonic()
            self.metrics.ack_latency.add(now - tick_start)
            self.metrics.ack_send.add(now - queued)

    def _gone(self, exc: BaseException | None) -> None:
        """The client went away (or a send failed): the reader ends the connection; the sender
        task ends too."""
        log.debug("send to a closed websocket: %r", exc)
        if not self.closed:
            self.closed = True
            self._put(None)

    def close(self, code: int = 1000) -> None:
        if not self.closed:
            self.closed = True
            self.close_code = code
            self._put(None)

    async def run_sender(self) -> None:
        ws = self.websocket
        metrics = self.metrics
        outbox = self._outbox
        try:
            while True:
                if not outbox:
                    self._wake = asyncio.get_running_loop().create_future()
                    await self._wake
                    continue
                if self._writing is not None:  # a write begun at once comes first
                    await asyncio.wait([self._writing])
                    continue
                item = outbox.popleft()
                if item is None:
                    break
                text, tick_start, queued = item
                await ws.send_text(text)
                if tick_start is not None:
                    now = time.monotonic()
                    metrics.ack_latency.add(now - tick_start)
                    metrics.ack_send.add(now - queued)
        except _GONE as exc:  # the client went away: the reader ends the connection
            log.debug("send to a closed websocket: %r", exc)
            self.closed = True
            return
        except Exception:  # a bug: said, and this connection ends (the trial goes on)
            log.exception("the sender of a websocket failed; closing this connection")
            self.closed = True
            return
        try:
            await ws.close(self.close_code or 1000)
        except _GONE:
            pass  # closed from the other side meanwhile
        except Exception:
            log.exception("closing a websocket failed")


__all__ = [
    "CLOSE_BACKLOG",
    "CLOSE_GOING_AWAY",
    "CLOSE_SERVER_ERROR",
    "CLOSE_TOO_MANY",
    "CLOSE_TRIAL_CLOSED",
    "CLOSE_UNKNOWN",
    "WRITE_TEXT",
    "Connection",
]
