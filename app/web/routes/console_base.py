"""What every part of the experimenter console shares: its router settings, page rendering, the
study and reason of a request, reads and writes off the event loop, server-sent event streams
and ending a live trial from the console."""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from typing import Any, TypeVar

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import HTMLResponse, StreamingResponse
from sqlalchemy.orm import Session
from starlette.background import BackgroundTask

from app.console import roles
from app.console.accounts import LoginSession
from app.console.registry import StudyRegistry
from app.console.studies import StudyRecord
from app.live.rooms.encoding import dumps
from app.web.auth import GUARD
from app.web.templating import templates

T = TypeVar("T")

MAX_REASON = 500


def console_router() -> APIRouter:
    """A router of console routes: under ``/console``, every route behind login."""
    return APIRouter(prefix="/console", tags=["console"], dependencies=[GUARD])


def render(request: Request, name: str, context: dict[str, Any], status: int = 200) -> HTMLResponse:
    role = getattr(request.state, "role", None)
    context = {
        "csrf_token": request.state.csrf_token,
        "role": role,
        "can_act": roles.allows(role, roles.ACT),
        "can_manage": roles.allows(role, roles.MANAGE),
        "sees_ids": roles.sees_identifiers(role),
        **context,
    }
    return templates.TemplateResponse(request, name, context, status_code=status)


def registry_of(request: Request) -> StudyRegistry:
    registry: StudyRegistry = request.app.state.studies
    return registry


def study_by_id(request: Request, study_id: int) -> StudyRecord:
    for record in registry_of(request).records.values():
        if record.id == study_id:
            return record
    raise HTTPException(404, "no such study")


def reason_of(text: str) -> str:
    """The reason an experimenter gave for an action (required; kept in the actions log)."""
    text = (text or "").strip()
    if not text:
        raise HTTPException(422, "say why (the reason is kept in the actions log)")
    return text[:MAX_REASON]


async def write(request: Request, fn: Callable[[], T]) -> T:
    """``fn`` in the live server's writer (the one place that writes)."""
    result: T = await request.app.state.live.writer.run_sync(fn)
    return result


async def read(request: Request, fn: Callable[[Session], T]) -> T:
    """``fn(session)`` in a reader thread, off the event loop."""
    result: T = await request.app.state.live.read(fn)
    return result


_WHAT = {
    roles.WATCH: "watch it",
    roles.ACT: "exclude, end trials or export in it",
    roles.MANAGE: "change it or its members",
}


async def study_role(request: Request, login: LoginSession, study: str | None) -> str | None:
    """``login``'s role in the study named ``study`` (``admin`` for an admin; None: none, and
    for data of no study, or of a study without a record, only admins have one)."""
    if login.is_admin:
        return roles.ADMIN
    record = registry_of(request).records.get(study) if study else None
    if record is None:
        return None
    study_id = record.id
    role: str | None = await read(
        request, lambda s: roles.role_in(s, login.experimenter_id, study_id)
    )
    return role


async def require(request: Request, login: LoginSession, study: str | None, ability: str) -> str:
    """``login``'s role in the study, which must allow ``ability`` (else 403, nothing done);
    kept as ``request.state.role`` for the page."""
    role = await study_role(request, login, study)
    if not roles.allows(role, ability):
        if role is None:
            raise HTTPException(403, "your account has no role in this study")
        raise HTTPException(403, f"as a {role} of this study your account may not {_WHAT[ability]}")
    assert role is not None
    request.state.role = role
    return role


async def end_live_trial(request: Request, token: str | None, reason: str) -> bool:
    """End the live trial ``token`` from the console: marked invalid with ``reason``, its
    sockets told and closed, wherever it is hosted (another worker, under shared hosting).
    False when there is no live trial of that token."""
    if not token:
        return False
    stopped: bool = await request.app.state.live.stop_trial(token, reason)
    return stopped


async def _sse(request: Request, values: AsyncIterator[Any]) -> AsyncIterator[bytes]:
    try:
        async for value in values:
            # the browser went away, or the server is stopping (the view reconnects to another)
            if await request.is_disconnected() or getattr(request.app.state, "stopping", False):
                break
            text = value if isinstance(value, bytes) else dumps(value).encode()
            yield b"data: " + text + b"\n\n"
    finally:
        await values.aclose()  # type: ignore[attr-defined]  # typed as an iterable; every caller passes a generator


def _release(streams: dict[int, int], key: int) -> None:
    left = streams.get(key, 1) - 1
    if left > 0:
        streams[key] = left
    else:
        streams.pop(key, None)


def event_stream(request: Request, values: AsyncIterator[Any]) -> StreamingResponse:
    """``values`` (JSON-able, or JSON already encoded as bytes) as server-sent events.

    One login holds at most ``console_streams_per_login`` streams at once in this process (a
    stream holds a task and a reader's work each period); one more is refused with 429 and
    ``Retry-After`` until one of them closes."""
    login = getattr(request.state, "experimenter", None)
    background = None
    if login is not None:
        state = request.app.state
        streams: dict[int, int] = getattr(state, "console_streams", None) or {}
        state.console_streams = streams
        limit = state.settings.console_streams_per_login
        if streams.get(login.session_id, 0) >= limit:
            raise HTTPException(
                429,
                f"this login has {limit} live views open already: close one and try again",
                headers={"Retry-After": "5"},
            )
        streams[login.session_id] = streams.get(login.session_id, 0) + 1
        # run when the response is done: the stream ended or its client went away
        background = BackgroundTask(_release, streams, login.session_id)
    return StreamingResponse(
        _sse(request, values),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
        background=background,
    )


__all__ = [
    "MAX_REASON",
    "console_router",
    "end_live_trial",
    "event_stream",
    "read",
    "reason_of",
    "registry_of",
    "render",
    "require",
    "study_by_id",
    "study_role",
    "write",
]
