"""The proxy's own error pages, made from the app's message page (``deploy/errors/*.http``).

When no worker can answer (every one down, or every one's readiness failing: a read-only or
full database), HAProxy answers by itself. With these ``errorfile``s it shows the same page a
participant sees from the app itself — what happened in plain words, that nothing was lost,
and "Try again" — with ``Retry-After``, instead of HAProxy's bare page.
``sartrust proxy-config --write-errorfiles DIR`` writes them; ``deploy/errors/`` holds them
(a test keeps the two equal).
"""

from __future__ import annotations

from pathlib import Path

from starlette.requests import Request

#: status -> (title, message): what the proxy's answer means to a participant
PAGES = {
    502: (
        "The study server did not answer",
        "The study's server stopped while answering; what you saved before is kept. "
        "Please try again in a minute.",
    ),
    503: (
        "The study is not available right now",
        "The study's server cannot take requests at the moment (it is restarting, or cannot "
        "save data); everything you saved is kept. Please try again in a minute.",
    ),
    504: (
        "The study server is taking too long",
        "The study's server did not answer in time; what you saved before is kept. "
        "Please try again in a minute.",
    ),
}
RETRY_SECONDS = 30


def errorfile(status: int) -> bytes:
    """A whole HTTP response for HAProxy's ``errorfile`` (status line, headers, the page)."""
    from app.web.errors import message_page

    scope = {"type": "http", "method": "GET", "path": "/", "query_string": b"", "headers": []}
    title, message = PAGES[status]
    page = message_page(
        Request(scope), status, title, message, headers={"Retry-After": str(RETRY_SECONDS)}
    )
    body = bytes(page.body)
    reason = {502: "Bad Gateway", 503: "Service Unavailable", 504: "Gateway Timeout"}[status]
    head = (
        f"HTTP/1.1 {status} {reason}\r\n"
        "Content-Type: text/html; charset=utf-8\r\n"
        f"Retry-After: {RETRY_SECONDS}\r\n"
        "Cache-Control: no-store\r\n"
        "Connection: close\r\n"
        f"Content-Length: {len(body)}\r\n\r\n"
    )
    return head.encode() + body


def write_errorfiles(folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for status in PAGES:
        path = folder / f"{status}.http"
        path.write_bytes(errorfile(status))
        written.append(path)
    return written


__all__ = ["PAGES", "errorfile", "write_errorfiles"]
