"""The server tells its service manager when it is ready and when it stops (sd_notify).

systemd (``Type=notify``) and anything else that sets ``NOTIFY_SOCKET`` — the tests start
servers this way — learn that the server listens the moment it does, instead of asking it
until it answers. The protocol: one datagram such as ``READY=1`` to the Unix socket named by
``NOTIFY_SOCKET`` (``@name`` is Linux's abstract namespace). Without it nothing is sent.
"""

from __future__ import annotations

import logging
import os
import socket
from typing import Any

import uvicorn

log = logging.getLogger(__name__)


def notify(state: str) -> bool:
    """Send ``state`` (``READY=1``, ``STOPPING=1``) to ``NOTIFY_SOCKET``; whether it was sent."""
    address = os.environ.get("NOTIFY_SOCKET")
    if not address:
        return False
    if address.startswith("@"):
        address = "\0" + address[1:]
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
            sock.connect(address)
            sock.sendall(state.encode())
    except OSError as exc:  # a manager gone away must not take the server with it
        log.warning("could not notify %s of %s: %s", address.lstrip("\0"), state, exc)
        return False
    return True


class NotifyingServer(uvicorn.Server):
    """uvicorn's server, notifying ``READY=1`` once its sockets listen (after the app's
    startup, so the first request finds the live server running) and ``STOPPING=1``."""

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        await super().startup(sockets)
        if self.started:
            notify("READY=1")

    async def shutdown(self, sockets: Any = None) -> None:
        notify("STOPPING=1")
        # uvicorn waits for open responses before the app's own shutdown: a console's live view
        # (a stream without end) would hold the stop for as long as its browser stays
        state = getattr(self.config.app, "state", None)
        if state is not None:
            state.stopping = True
        await super().shutdown(sockets)
