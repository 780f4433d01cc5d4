"""A Python client of the live trial websocket (protocol v1), for bots, tests and the benchmark.

It keeps the participant view merged from ``state`` and ``tick`` messages (``view.update(patch)``),
numbers its inputs, and resolves an awaitable per input when its ``ack`` arrives::

    async with await TrialClient.connect("ws://127.0.0.1:8000/ws/trial/TOKEN") as client:
        ack = await client.act({"kind": "inquire", "robot": "R1"})
        await client.wait_for(lambda c: len(c.view["messages"]) >= 2)

After a dropped connection, ``await client.reconnect()`` opens a new socket, takes the fresh
state and re-sends the inputs still waiting for an ack (the server acks applied ones again and
applies nothing twice).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import Callable
from typing import Any

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake


class ClientError(Exception):
    """The server answered with an ``error`` message."""

    def __init__(self, message: dict[str, Any]) -> None:
        super().__init__(f"{message.get('code')}: {message.get('message')}")
        self.code = message.get("code")
        self.message = message


def resolve_ws_url(url: str, page: str) -> str:
    """The ``ws://``/``wss://`` URL of ``url`` (a page's ``data-ws-url``, a path relative to
    the site) for a page at ``page`` (``http(s)://host[:port]/...``), as the browser makes it."""
    from urllib.parse import urljoin

    if url.startswith(("ws://", "wss://")):
        return url
    absolute = urljoin(page, url)
    return "ws" + absolute.removeprefix("http") if absolute.startswith("http") else absolute


class TrialClient:
    def __init__(self, url: str) -> None:
        self.url = url
        self.ws: ClientConnection | None = None
        self.view: dict[str, Any] = {}
        self.tick = 0
        self.time = 0.0
        self.status: str | None = None
        self.time_scale = 1.0
        self.tick_rate = 10.0
        self.ended: dict[str, Any] | None = None
        self.errors: list[dict[str, Any]] = []
        self.acks: dict[int, dict[str, Any]] = {}
        self.next_seq = 1
        self.messages_received = 0
        #: optional hook called with every message (after the view is updated)
        self.on_message: Callable[[dict[str, Any]], None] | None = None
        self._waiting: dict[int, asyncio.Future[dict[str, Any]]] = {}
        self._unacked: dict[int, dict[str, Any]] = {}
        self._pending_errors: dict[int, asyncio.Future[dict[str, Any]]] = {}
        self._changed = asyncio.Event()
        self._reader: asyncio.Task[None] | None = None
        self._state_seen: asyncio.Event = asyncio.Event()
        self.closed = asyncio.Event()
        self.close_code: int | None = None

    # -- connection ------------------------------------------------------------------------
    @classmethod
    async def connect(cls, url: str, *, timeout: float = 10.0) -> TrialClient:
        client = cls(url)
        await client._open(timeout)
        return client

    async def _open(self, timeout: float) -> None:
        self._state_seen = asyncio.Event()
        self.closed = asyncio.Event()
        self.ws = await connect(self.url, open_timeout=timeout, max_size=2**22)
        self._reader = asyncio.create_task(self._read())
        waiters = [
            asyncio.create_task(self._state_seen.wait()),
            asyncio.create_task(self.closed.wait()),
        ]
        await asyncio.wait(waiters, timeout=timeout, return_when=asyncio.FIRST_COMPLETED)
        for waiter in waiters:  # the other one would be left pending
            waiter.cancel()
        if not self._state_seen.is_set():
            if self.errors:
                raise ClientError(self.errors[-1])
            if self.ended is not None:
                return
            raise TimeoutError(f"no state from {self.url}")

    async def reconnect(self, *, timeout: float = 10.0) -> None:
        await self.close()
        await self._open(timeout)
        for seq, inp in sorted(self._unacked.items()):
            await self._send({"v": 1, "type": "input", "seq": seq, "input": inp})

    async def reconnect_until_back(
        self, *, timeout: float = 60.0, wait: float = 0.25, max_wait: float = 4.0
    ) -> int:
        """Reconnect until the server takes this trial back (as the browser's backoff does):
        refusals while the trial waits for its storage (close 1013) or while the server is down
        are retried, ``wait`` doubling up to ``max_wait`` seconds. Returns the number of attempts; :class:`TimeoutError` after ``timeout``."""
        deadline = time.monotonic() + timeout
        attempts = 0
        while True:
            attempts += 1
            try:
                await self.reconnect(timeout=min(10.0, max(0.5, deadline - time.monotonic())))
                if not self.closed.is_set() or self.ended is not None:
                    return attempts
            except (ClientError, OSError, TimeoutError, ConnectionClosed, InvalidHandshake) as exc:
                if isinstance(exc, ClientError) and exc.code not in ("server_error",):
                    raise
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self.url}: not back after {attempts} attempts")
            await asyncio.sleep(wait)
            wait = min(2 * wait, max_wait)  # a backoff, as the browser's: 30 connects a minute

    async def close(self) -> None:
        if self.ws is not None:
            await self.ws.close()
        if self._reader is not None:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._reader
            self._reader = None

    async def __aenter__(self) -> TrialClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # -- sending -----------------------------------------------------------------------------
    async def _send(self, message: dict[str, Any]) -> None:
        assert self.ws is not None
        await self.ws.send(json.dumps(message))

    async def send_input(self, inp: Any) -> int:
        """Send an input (a dict or an ``app.game.inputs`` object); returns its seq."""
        data = inp if isinstance(inp, dict) else inp.to_dict()
        seq = self.next_seq
        self.next_seq += 1
        self._unacked[seq] = data
        self._waiting[seq] = asyncio.get_running_loop().create_future()
        await self._send({"v": 1, "type": "input", "seq": seq, "input": data})
        return seq

    async def wait_ack(self, seq: int, timeout: float = 10.0) -> dict[str, Any]:
        """The ack of input ``seq``; :class:`ClientError` if the server refused it."""
        if seq in self.acks:
            return self.acks[seq]
        fut = self._waiting.setdefault(seq, asyncio.get_running_loop().create_future())
        return await asyncio.wait_for(asyncio.shield(fut), timeout)

    async def act(self, inp: Any, timeout: float = 10.0) -> dict[str, Any]:
        return await self.wait_ack(await self.send_input(inp), timeout)

    async def ping(self) -> None:
        await self._send({"v": 1, "type": "ping"})

    async def wait_for(
        self, predicate: Callable[[TrialClient], bool], timeout: float = 10.0
    ) -> None:
        """Wait until ``predicate(self)`` holds (checked after every message)."""
        deadline = time.monotonic() + timeout
        while not predicate(self):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError("condition not reached")
            if self.closed.is_set():
                raise ConnectionError(f"connection closed ({self.close_code})")
            self._changed.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._changed.wait(), min(remaining, 0.5))

    # -- receiving ---------------------------------------------------------------------------
    async def _read(self) -> None:
        assert self.ws is not None
        try:
            async for text in self.ws:
                self._handle(json.loads(text))
        except ConnectionClosed:
            pass
        finally:
            self.close_code = self.ws.close_code
            self.closed.set()
            self._changed.set()

    def _handle(self, msg: dict[str, Any]) -> None:
        self.messages_received += 1
        kind = msg.get("type")
        if kind == "state":
            self.view = dict(msg["view"])
            self.tick, self.time, self.status = msg["tick"], msg["time"], msg["status"]
            self.time_scale, self.tick_rate = msg["time_scale"], msg["tick_rate"]
            self.next_seq = max(self.next_seq, msg["last_seq"] + 1)
            self._state_seen.set()
        elif kind == "tick":
            self.view.update(msg["patch"])
            self.tick, self.time = msg["tick"], msg["time"]
        elif kind == "ack":
            seq = msg["seq"]
            self.acks[seq] = msg
            self._unacked.pop(seq, None)
            fut = self._waiting.pop(seq, None)
            if fut is not None and not fut.done():
                fut.set_result(msg)
        elif kind == "error":
            self.errors.append(msg)
            failed = msg.get("seq")
            fut = self._waiting.pop(failed, None) if isinstance(failed, int) else None
            if isinstance(failed, int) and fut is not None and not fut.done():
                self._unacked.pop(failed, None)
                fut.set_exception(ClientError(msg))
        elif kind == "resumed":
            self.status = "running"
        elif kind == "ended":
            self.ended = msg
            self.status = msg.get("status", "ended")
        if self.on_message is not None:
            self.on_message(msg)
        self._changed.set()


__all__ = ["ClientError", "TrialClient"]
