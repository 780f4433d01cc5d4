"""The console's live monitor of a study: a snapshot on request, and pushed snapshots (one a
second, computed once per study however many experimenters watch; see
:mod:`app.console.monitor` for what runs where)."""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from typing import Any

from fastapi import Request
from fastapi.responses import Response, StreamingResponse
from sqlalchemy.orm import Session

from app.console import roles
from app.console.monitor import (
    MonitorHub,
    StudyRowsCache,
    room_states,
    study_rows,
    study_snapshot,
)
from app.console.registry import StudyRegistry
from app.console.roles import strip_identifiers
from app.live.rooms.encoding import dumps
from app.web.auth import ExperimenterDep
from app.web.routes.console_base import console_router, event_stream, require, study_by_id

router = console_router()

SNAPSHOT_PERIOD = 1.0  # s between monitor updates (the issue asks for < 2 s)


async def _study_snapshot(
    app: Any, name: str, rows_of: Callable[[Session, str], dict[str, Any]]
) -> bytes:
    """A study's monitor snapshot as JSON text: the rooms' state is taken here, on the event
    loop (plain values); reading the rows, building the snapshot and encoding it run in a
    reader thread."""
    registry: StudyRegistry = app.state.studies
    protocol, record = registry.by_name[name].protocol, registry.records[name]
    rooms = room_states(app.state.live.rooms)

    def build(s: Session) -> bytes:
        snapshot = study_snapshot(protocol, rows_of(s, name), rooms, record=record)
        return dumps(snapshot).encode()

    result: bytes = await app.state.live.read(build)
    return result


def monitor_hub(request: Request) -> MonitorHub:
    hub = getattr(request.app.state, "monitor_hub", None)
    if hub is None:
        app = request.app
        cache = StudyRowsCache()  # the pushes re-read a study's rows only when they changed

        async def produce(name: str) -> bytes:
            return await _study_snapshot(app, name, cache.rows)

        hub = MonitorHub(produce, period=SNAPSHOT_PERIOD)
        request.app.state.monitor_hub = hub
    return hub


async def _without_identifiers(values: AsyncIterator[bytes]) -> AsyncIterator[bytes]:
    """The hub's snapshots with the crowdsourcing ids taken out (what a viewer is sent)."""
    try:
        async for value in values:
            yield strip_identifiers(value)
    finally:
        await values.aclose()  # type: ignore[attr-defined]  # the hub's watch is a generator


@router.get("/api/studies/{study_id}/snapshot", name="console_study_snapshot")
async def study_snapshot_json(request: Request, study_id: int, login: ExperimenterDep) -> Response:
    """The monitor's snapshot now, read afresh (the pushes' cache is not used)."""
    record = study_by_id(request, study_id)
    role = await require(request, login, record.name, roles.WATCH)
    text = await _study_snapshot(request.app, record.name, study_rows)
    if not roles.sees_identifiers(role):
        text = strip_identifiers(text)
    return Response(text, media_type="application/json")


@router.get("/api/studies/{study_id}/events", name="console_study_events")
async def study_events(
    request: Request, study_id: int, login: ExperimenterDep
) -> StreamingResponse:
    record = study_by_id(request, study_id)
    role = await require(request, login, record.name, roles.WATCH)
    values = monitor_hub(request).watch(record.name)
    if not roles.sees_identifiers(role):
        values = _without_identifiers(values)
    return event_stream(request, values)


__all__ = ["SNAPSHOT_PERIOD", "monitor_hub", "router"]
