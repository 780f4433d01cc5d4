"""Bounded work for anonymous clients: request bodies limited while they stream, and rate limits
per client address (the ``limits`` library's moving windows, in memory).

Every limit is a field of :class:`ClientLimits` (``SARTRUST_LIMITS__<NAME>``); a limited request
gets the shared message page (429, or 413 for a body) naming when to try again, with
``Retry-After``. Limits are per client address (``request.client.host``; behind a reverse proxy
run ``sartrust serve --forwarded-allow-ips PROXY`` so that it is the visitor's; by default no
forwarded header is believed), never global: one client
cannot lock others out, and a returning participant is never counted as a newcomer.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

from limits import RateLimitItem, parse
from limits.storage import MemoryStorage
from limits.strategies import MovingWindowRateLimiter
from pydantic import BaseModel, ConfigDict, Field
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.i18n import N_


class ClientLimits(BaseModel):
    """What one client address may make the server do (``limits`` notation: ``N/minute``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_body_bytes: int = Field(
        65_536, ge=1024, description="largest request body; longer ones are cut off at this size"
    )
    study_entries: str = Field(
        "30/hour", description="new participants one address may start through /study"
    )
    demo_trials: str = Field("20/hour", description="demo trials one address may start (/play)")
    pages: str = Field("300/minute", description="study page views and form posts per address")
    websocket_connects: str = Field(
        "120/minute", description="websocket connections one address may open"
    )
    trial_connects: str = Field(
        "30/minute", description="connections to one trial (each connect/close cycle logs rows)"
    )
    messages: str = Field(
        "30/second", description="websocket messages one connection may send (pings included)"
    )

    def item(self, name: str) -> RateLimitItem:
        return parse(getattr(self, name))


class RateLimiter:
    """Moving-window rate limits by (limit name, key), in this process's memory."""

    def __init__(self, config: ClientLimits) -> None:
        self.config = config
        self._storage = MemoryStorage()
        self._limiter = MovingWindowRateLimiter(self._storage)
        self._items = {
            name: config.item(name)
            for name in ClientLimits.model_fields
            if isinstance(getattr(config, name), str)
        }

    def hit(self, name: str, key: str) -> int | None:
        """Count one more for ``key`` under limit ``name``; None if allowed, else the whole
        seconds until it would be."""
        item = self._items[name]
        if self._limiter.hit(item, name, key):
            return None
        reset = self._limiter.get_window_stats(item, name, key).reset_time
        return max(1, math.ceil(reset - time.time()))

    def own_window(self, name: str) -> OwnWindow:
        """A window of limit ``name`` for one owner to keep (see :class:`OwnWindow`)."""
        return OwnWindow(self._items[name])

    def describe(self, name: str) -> str:
        item = self._items[name]
        unit = item.GRANULARITY.name
        per = f"{item.multiples} {unit}s" if item.multiples != 1 else unit
        return f"{item.amount} per {per}"

    def describe_message(self, name: str) -> str:
        """:meth:`describe` as a text a page shows in its language ("300 per minute")."""
        from app.i18n import Message

        item = self._items[name]
        unit = item.GRANULARITY.name
        if item.multiples == 1:
            return Message("{amount} per {unit}", amount=item.amount, unit=Message(unit))
        return Message(
            "{amount} per {n} {units}",
            amount=item.amount,
            n=item.multiples,
            units=Message(f"{unit}s"),
        )

    def reset(self) -> None:
        self._storage.reset()


class OwnWindow:
    """One key's moving-window limit, kept by its owner (a websocket's message limit).

    The same rule as :class:`RateLimiter`'s moving windows (at most ``amount`` hits in any
    ``seconds``, the ends included, as there), in a deque of the last ``amount`` hit times. The shared ``limits`` memory
    storage suits the rare per-address hits, not a hit per message: its expiry timer restarts
    every 10 ms after a hit and walks every key, which at 500 sockets took a fifth of the
    server's CPU (``bench/load.py``'s profile).
    """

    __slots__ = ("_hits", "amount", "seconds")

    def __init__(self, item: RateLimitItem) -> None:
        self.amount = item.amount
        self.seconds = float(item.get_expiry())
        self._hits: deque[float] = deque(maxlen=item.amount)

    def hit(self, now: float | None = None) -> bool:
        """Count one more hit at ``now`` (monotonic seconds); False (not counted) if over."""
        now = time.monotonic() if now is None else now
        hits = self._hits
        if len(hits) == self.amount and now - hits[0] <= self.seconds:
            return False
        hits.append(now)
        return True


def client_key(scope_or_request: Any) -> str:
    client = getattr(scope_or_request, "client", None)
    if client is None and isinstance(scope_or_request, dict):
        client = scope_or_request.get("client")
    if not client:
        return "unknown"
    return str(client[0] if isinstance(client, tuple | list) else client.host)


class BodyTooLarge(Exception):
    pass


class BodyLimitMiddleware:
    """Refuses an HTTP request body longer than its limit as it streams in: a declared
    ``Content-Length`` over the limit is answered before any of it is read, and a body without
    one (chunked) is cut off at the limit; either way the answer is 413 and nothing past the
    limit is ever buffered. The limit is ``max_bytes``, or ``larger[path]`` for the few routes
    that take a file (the console's protocol upload: 256 kB and its form)."""

    def __init__(self, app: ASGIApp, max_bytes: int, larger: dict[str, int] | None = None) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.larger = dict(larger or {})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.larger.get(scope.get("path", ""), self.max_bytes)
        for name, value in scope.get("headers", ()):
            if name == b"content-length" and (not value.isdigit() or int(value) > limit):
                await self._refuse(scope, receive, send, limit)
                return
        seen = 0
        started = False
        cut_off = False  # the body went over: whatever the app answers, the answer is 413

        async def limited_receive() -> Message:
            nonlocal seen, cut_off
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    cut_off = True
                    raise BodyTooLarge
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if cut_off:  # the app caught the cut-off (a form parser's 400): answer 413 instead
                if not started:
                    started = True
                    await self._refuse(scope, receive, send, limit)
                return
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge:
            if not started:
                started = True
                await self._refuse(scope, receive, send, limit)

    async def _refuse(self, scope: Scope, receive: Receive, send: Send, limit: int) -> None:
        from starlette.requests import Request

        from app.web.errors import is_api, message_page

        request = Request(scope, receive)
        from app.i18n import Message

        text = Message(
            "What was sent is larger than this server accepts ({limit} bytes); nothing was saved.",
            limit=limit,
        )
        if is_api(request):
            from fastapi.responses import JSONResponse

            response: Any = JSONResponse({"detail": str(text)}, status_code=413)
        else:
            response = message_page(request, 413, N_("Too much data"), text)
        response.headers["Connection"] = "close"
        await response(scope, receive, send)


#: the words of a limit's time unit (the catalog's: `describe_message` names them by variable)
TIME_UNITS = (
    N_("second"), N_("seconds"), N_("minute"), N_("minutes"),
    N_("hour"), N_("hours"), N_("day"), N_("days"),
)  # fmt: skip


def too_many(request: Any, limiter: RateLimiter, name: str, retry: int, what: str) -> Any:
    """The 429 message page (or JSON under /api) for limit ``name``, naming when to retry;
    ``what`` is a catalog text (``N_("page requests")``)."""
    from app.i18n import Message
    from app.web.errors import is_api, message_page

    if retry < 120:
        when = Message("{n} seconds", n=retry)
    else:
        when = Message("{n} minutes", n=math.ceil(retry / 60))
    text = Message(
        "Too many {what} came from your address ({limit} at most). Please try again in {when}.",
        what=Message(what), limit=limiter.describe_message(name), when=when,
    )  # fmt: skip
    headers = {"Retry-After": str(retry)}
    if is_api(request):
        from fastapi.responses import JSONResponse

        return JSONResponse({"detail": str(text)}, status_code=429, headers=headers)
    return message_page(request, 429, N_("Please wait a moment"), text, headers=headers)


__all__ = [
    "BodyLimitMiddleware",
    "ClientLimits",
    "OwnWindow",
    "RateLimiter",
    "client_key",
    "too_many",
]
