"""Security headers on every HTTP answer (``app.web.main`` installs :class:`SecurityHeaders`).

- ``Content-Security-Policy``: scripts, styles, images, fonts and connections (the trial's
  websocket included: CSP's ``'self'`` covers ``ws:``/``wss:`` of the same host) from this
  site only; **no inline script** (every script is a file under ``/static``; inline *styles*
  stay allowed, for ``style=`` attributes); no plugins, no ``<base>``, forms post here only, and
  ``frame-ancestors 'none'``: no other site may frame a page (the console cannot be
  click-jacked). A route that needs another policy sets its own header (the API page).
- ``X-Frame-Options: DENY`` for browsers without ``frame-ancestors``;
  ``X-Content-Type-Options: nosniff``; ``Referrer-Policy: no-referrer`` (a participant's page
  URL holds their code: it must not reach a completion site in ``Referer``);
  ``Cross-Origin-Opener-Policy: same-origin``.
- ``Strict-Transport-Security`` when the request came over TLS (``https``, as the proxy says
  through ``X-Forwarded-Proto`` when it is trusted, ``--forwarded-allow-ips``): browsers then
  keep to https for a year.
"""

from __future__ import annotations

from starlette.datastructures import MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; font-src 'self'; connect-src 'self'; object-src 'none'; "
    "base-uri 'none'; form-action 'self'; frame-ancestors 'none'"
)
HEADERS = {
    "content-security-policy": CSP,
    "x-frame-options": "DENY",
    "x-content-type-options": "nosniff",
    "referrer-policy": "no-referrer",
    "cross-origin-opener-policy": "same-origin",
}
HSTS = "max-age=31536000"


class SecurityHeaders:
    """Adds :data:`HEADERS` (and HSTS over https) to every HTTP response that lacks them."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        tls = scope.get("scheme") == "https"

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for name, value in HEADERS.items():
                    if name not in headers:
                        headers[name] = value
                if tls and "strict-transport-security" not in headers:
                    headers["strict-transport-security"] = HSTS
            await send(message)

        await self.app(scope, receive, with_headers)


__all__ = ["CSP", "HEADERS", "HSTS", "SecurityHeaders"]
