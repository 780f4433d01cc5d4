"""The server's websocket protocol: uvicorn's, with a direct way to write a text frame.

A tick message goes to every participant every tick. Through the ASGI interface each one
builds a coroutine, awaits uvicorn's ``writable`` event, passes starlette's exception wrapper
and our middlewares' send wrappers, and has ``websockets`` build a :class:`Frame` and serialize
it. :class:`FrameProtocol` puts one function in the websocket's ASGI scope
(``scope["extensions"]["sartrust.write_text"]``) that writes a text message as one unmasked,
unfragmented RFC 6455 frame straight to the transport (several messages, such as an ack and
the tick after it, in one write), in the same bytes ``websockets`` would
write (no extension is negotiated: the server turns permessage-deflate off). It writes only
while the ASGI path would write at once — the handshake done, no close sent or received, the
transport not paused — and otherwise returns ``False``, and the caller sends through ASGI as
before (which then waits, or raises the disconnect).
"""

from __future__ import annotations

from typing import Any

from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol
from websockets.protocol import State

from app.live.rooms.connection import WRITE_TEXT

_OPEN = State.OPEN


def text_frame(data: bytes) -> bytes:
    """One final text frame of ``data`` (UTF-8) from a server: no mask, no extension."""
    n = len(data)
    if n < 126:
        return bytes((0x81, n)) + data
    if n < 65536:
        return b"\x81\x7e" + n.to_bytes(2, "big") + data
    return b"\x81\x7f" + n.to_bytes(8, "big") + data


#: The protocol's state that `write_text` reads (uvicorn's internals, not its API): a uvicorn
#: without one of them gets no direct write, and every message goes through ASGI.
_STATE = (
    "disconnected",
    "close_sent",
    "handshake_complete",
    "initial_response",
    "writable",
    "transport",
)


def _knows(protocol: WebSocketsSansIOProtocol) -> bool:
    return all(hasattr(protocol, name) for name in _STATE) and hasattr(
        protocol.conn, "expect_continuation_frame"
    )


class FrameProtocol(WebSocketsSansIOProtocol):
    """uvicorn's sans-I/O websocket protocol with ``sartrust.write_text`` in the scope."""

    def handle_connect(self, event: Any) -> None:
        super().handle_connect(event)
        scope = getattr(self, "scope", None)
        if scope is not None and not self.conn.extensions and _knows(self):
            scope["extensions"][WRITE_TEXT] = self.write_text

    def write_text(self, *texts: str) -> bool:
        """Write ``texts`` now, a frame each, in one write to the transport, if the ASGI send
        would write at once; ``False`` (nothing written) if it would wait, or fail."""
        if (
            self.disconnected
            or self.close_sent
            or not self.handshake_complete
            or self.initial_response is not None
            or not self.writable.is_set()
            or self.conn.state is not _OPEN
            or self.conn.expect_continuation_frame
            or self.transport.is_closing()
        ):
            return False
        if len(texts) == 1:
            self.transport.write(text_frame(texts[0].encode()))
        else:
            self.transport.write(b"".join([text_frame(t.encode()) for t in texts]))
        return True


__all__ = ["FrameProtocol", "text_frame"]
