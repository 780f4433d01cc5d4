"""The event loop's end of the socket to the writer process."""

from __future__ import annotations

import asyncio
import logging
import pickle
import struct
from typing import Any, Protocol

from app.live.storage.committer import Reply


class LinkOwner(Protocol):
    """What the link reports to (the :class:`~app.live.storage.writer.Writer`)."""

    def _completed(self, *reply: Any) -> None: ...

    def _link_lost(self, link: _ProcessLink, exc: BaseException | None) -> None: ...


log = logging.getLogger(__name__)


class _ProcessLink:
    """The event loop's end of the socket to a writer process: write sets are written to it
    from the loop (buffered when the socket is full) and answers read by the loop's selector,
    so no thread (and no GIL hand-off) sits between a tick and its commit. The framing is
    multiprocessing's (a 4-byte big-endian length, or -1 and an 8-byte one, then the pickle),
    so the process reads it with ``Connection.recv``."""

    def __init__(self, writer: LinkOwner, sock: Any, loop: asyncio.AbstractEventLoop) -> None:
        self.writer = writer
        self.sock = sock
        self.loop = loop
        self.fd = sock.fileno()
        self.inbox = bytearray()
        self.outbox = bytearray()
        self.last_sent = 0  # the last write set id written to this process
        self.closed = asyncio.Event()
        loop.add_reader(self.fd, self._readable)

    def send(self, message: Any) -> None:
        if self.closed.is_set():
            return  # a new process takes the next write sets; this one's are failed
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        n = len(data)
        head = struct.pack("!i", n) if n <= 0x7FFFFFFF else struct.pack("!iQ", -1, n)
        if self.outbox:
            self.outbox += head + data
            return
        data = head + data
        try:
            sent = self.sock.send(data)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError as exc:
            self._lost(exc)
            return
        if sent < len(data):
            self.outbox += data[sent:]
            self.loop.add_writer(self.fd, self._writable)

    def _writable(self) -> None:
        try:
            sent = self.sock.send(self.outbox)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._lost(exc)
            return
        del self.outbox[:sent]
        if not self.outbox:
            self.loop.remove_writer(self.fd)

    def _readable(self) -> None:
        try:
            data = self.sock.recv(1 << 20)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._lost(exc)
            return
        if not data:
            self._lost(None)
            return
        buf = self.inbox
        buf += data
        while len(buf) >= 4:
            (n,) = struct.unpack_from("!i", buf)
            head = 4
            if n == -1:
                if len(buf) < 12:
                    return
                (n,) = struct.unpack_from("!Q", buf, 4)
                head = 12
            if len(buf) < head + n:
                return
            reply: Reply = pickle.loads(bytes(buf[head : head + n]))
            del buf[: head + n]
            self.writer._completed(*reply)

    def _lost(self, exc: BaseException | None) -> None:
        if self.closed.is_set():
            return
        self.close()
        self.writer._link_lost(self, exc)

    def close(self) -> None:
        if not self.closed.is_set():
            self.closed.set()
            self.loop.remove_reader(self.fd)
            self.loop.remove_writer(self.fd)
            self.sock.close()
