"""Error and message pages: one template for every page that is not the game or a study step.

A page whose write the database refuses (full disk, read-only file or database) is the "we
could not save this, please retry" page with status 503 and ``Retry-After``, never a 500.

Every HTTP error outside ``/api`` is answered with ``templates/message.html`` — what happened in
plain words and what to do next — so a participant never meets a raw JSON body or a bare
server page. Under ``/api`` errors stay JSON (``{"detail": ...}``, FastAPI's shape).

Routes that want their own wording either call `message_page` directly or raise
``HTTPException(status, detail="A plain sentence.", headers={"Retry-After": "30"})``: the
detail becomes the page's message and ``Retry-After`` its advice to retry.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, Response
from sqlalchemy.exc import SQLAlchemyError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.i18n import N_
from app.web.templating import templates

log = logging.getLogger(__name__)

API_PREFIX = "/api"


@dataclass(frozen=True, slots=True)
class Action:
    """A next step offered on a message page: a link (``href``), primary or not."""

    label: str
    href: str
    primary: bool = False


HOME = Action(N_("Go to the start page"), "/")

#: Title and message for each status a visitor may meet, in plain words.
_DEFAULTS: dict[int, tuple[str, str]] = {
    400: (N_("This request cannot be used"), N_("The address or the form sent is not one this "
          "server understands.")),
    403: (N_("Not available"), N_("This page is not open to you.")),
    404: (N_("Page not found"), N_("There is no page at this address. Please check the link you "
          "were given.")),
    405: (N_("Not possible here"), N_("This page cannot be used that way.")),
    409: (N_("Not possible here"), N_("This does not fit where you are now; nothing was changed.")),
    410: (N_("No longer available"), N_("This page was here once but is gone now.")),
    413: (N_("Too much data"), N_("What was sent is larger than this page accepts; nothing was "
          "saved.")),
    422: (N_("This address has a value that cannot be used"), N_("Please check the link you were "
          "given.")),
    429: (N_("Please wait a moment"), N_("Too many requests came at once. Please try again in a "
          "minute.")),
    500: (N_("Something went wrong on our side"), N_("The server could not finish this request. "
          "Nothing you sent before was lost; please try again in a minute.")),
    503: (N_("Please try again in a minute"), N_("The server is busy right now. Please reload this "
          "page in a minute.")),
}  # fmt: skip


def _default(status: int) -> tuple[str, str]:
    if status in _DEFAULTS:
        return _DEFAULTS[status]
    return _DEFAULTS[500] if status >= 500 else _DEFAULTS[400]


def _retry_seconds(headers: dict[str, str] | None) -> int | None:
    value = (headers or {}).get("Retry-After") or (headers or {}).get("retry-after")
    return int(value) if value is not None and value.isdigit() else None


def message_page(
    request: Request,
    status: int,
    title: str | None = None,
    message: str | None = None,
    *,
    actions: Sequence[Action] | None = None,
    headers: dict[str, str] | None = None,
    kind: str = "error",
) -> HTMLResponse:
    """The shared message page: `title` and `message` (the status's defaults when None; each
    an English text or `Message` the page shows in its language, app/web/templating.py),
    links to the next steps (the start page when none is given), and a "try again" button
    when `headers` carry ``Retry-After``."""
    default_title, default_message = _default(status)
    retry = _retry_seconds(headers)
    # "Try again" reloads this address; a leading "//" would make it another host's
    path = "/" + request.url.path.lstrip("/")
    query = request.url.query
    context: dict[str, Any] = {
        "retry_href": f"{path}?{query}" if query else path,
        "status": status,
        "title": title or default_title,
        "message": message or default_message,
        "actions": list(actions) if actions is not None else [HOME],
        "retry_after": retry,
        "kind": kind,
    }
    return templates.TemplateResponse(
        request, "message.html", context, status_code=status, headers=headers
    )


def is_api(request: Request) -> bool:
    path = request.url.path
    return path == API_PREFIX or path.startswith(API_PREFIX + "/")


def _plain_detail(status: int, detail: Any) -> str | None:
    """A detail worth showing as the message: a sentence, not the bare status phrase."""
    if not isinstance(detail, str) or not detail.strip():
        return None
    try:
        if detail == HTTPStatus(status).phrase:
            return None
    except ValueError:
        pass
    return detail


def _validation_message(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = [str(x) for x in err.get("loc", ()) if x not in ("query", "path", "body")]
        name = ".".join(loc) or "value"
        parts.append(f"“{name}”: {str(err.get('msg', 'not valid')).rstrip('.').lower()}")
    return (
        "The address has a value this page cannot use ("
        + "; ".join(parts)
        + "). "
        + ("Please check the link you were given.")
    )


async def _http_error(request: Request, exc: StarletteHTTPException) -> Response:
    headers = dict(exc.headers or {}) or None
    if is_api(request):
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers)
    if exc.status_code in (204, 304):
        return Response(status_code=exc.status_code, headers=headers)
    return message_page(
        request, exc.status_code, message=_plain_detail(exc.status_code, exc.detail),
        headers=headers,
    )  # fmt: skip


async def _validation_error(request: Request, exc: RequestValidationError) -> Response:
    if is_api(request):
        from fastapi.encoders import jsonable_encoder

        return JSONResponse({"detail": jsonable_encoder(exc.errors())}, status_code=422)
    return message_page(request, 422, message=_validation_message(exc))


#: how long a visitor is asked to wait before trying again when the database cannot be written
STORAGE_RETRY_SECONDS = 30
STORAGE_TITLE = N_("We could not save this")
STORAGE_MESSAGE = N_(
    "The server cannot save anything right now, so what you just sent was not saved. "
    "Everything you saved before is kept. Please wait a minute, then press “Try again” and "
    "send it once more."
)


async def _storage_error(request: Request, exc: Exception) -> Response:
    """A database error: when the database cannot be written (full disk, read-only file or
    database), the "could not save, please retry" page with 503 and ``Retry-After``; any other
    database error is a bug and goes on to the 500 handler (logged with its traceback)."""
    from app.data.db import storage_failure

    why = storage_failure(exc)
    if why is None:
        raise exc
    log.error("%s %s: the database cannot be written (%s)", request.method, request.url.path, why)
    headers = {"Retry-After": str(STORAGE_RETRY_SECONDS)}
    if is_api(request):
        return JSONResponse(
            {"detail": "could not save: the database cannot be written now; retry later"},
            status_code=503,
            headers=headers,
        )
    return message_page(request, 503, STORAGE_TITLE, STORAGE_MESSAGE, headers=headers)


async def _server_error(request: Request, exc: Exception) -> Response:
    # Starlette logs the traceback and re-raises after this response is sent.
    if is_api(request):
        return JSONResponse({"detail": "internal server error"}, status_code=500)
    return message_page(request, 500)


def install(app: FastAPI) -> None:
    """HTML error pages outside ``/api`` for every HTTP error, validation error and crash."""
    app.add_exception_handler(StarletteHTTPException, _http_error)  # type: ignore[arg-type]  # Starlette types a handler on Exception; it gets this subclass
    app.add_exception_handler(RequestValidationError, _validation_error)  # type: ignore[arg-type]  # as above
    app.add_exception_handler(SQLAlchemyError, _storage_error)
    app.add_exception_handler(Exception, _server_error)


__all__ = ["HOME", "Action", "install", "is_api", "message_page"]
