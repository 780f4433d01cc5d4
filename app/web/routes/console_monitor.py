"""The console's live monitor of a study: a snapshot on request (read afresh in a reader
thread), and pushed snapshots (one a second, computed once per study however many
experimenters watch, in the monitor's worker process; see :mod:`app.console.monitor`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fastapi import Request
from fastapi.responses import Response, StreamingResponse
from sqlalchemy.orm import Session

from app.console.monitor import (
    MonitorHub,
    MonitorWorker,
    StudyInfo,
    room_states,
    snapshot_json,
    study_rows,
    study_snapshot,
)
from app.console.registry import StudyRegistry
from app.live.encoding import dumps
from app.web.routes.console_base import console_router, event_stream, study_by_id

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
    """The app's monitor hub, made on first use, with the worker it runs the monitor's reads in
    (a process of its own unless ``live.compute`` is ``thread``)."""
    hub = getattr(request.app.state, "monitor_hub", None)
    if hub is None:
        app = request.app
        settings = app.state.settings
        worker = MonitorWorker(settings.database_url, mode=settings.live.compute)

        async def produce(name: str) -> bytes:
            registry: StudyRegistry = app.state.studies
            protocol, record = registry.by_name[name].protocol, registry.records[name]
            study = StudyInfo(record.name, record.status, record.target_completers, record.link)
            rooms = room_states(app.state.live.rooms)  # plain values, taken on the loop
            result: bytes = await worker.run(snapshot_json, worker.db_url, protocol, rooms, study)
            return result

        hub = MonitorHub(produce, period=SNAPSHOT_PERIOD, worker=worker)
        request.app.state.monitor_hub = hub
    return hub


@router.get("/api/studies/{study_id}/snapshot", name="console_study_snapshot")
async def study_snapshot_json(request: Request, study_id: int) -> Response:
    """The monitor's snapshot now, read afresh (the pushes' cache is not used)."""
    record = study_by_id(request, study_id)
    text = await _study_snapshot(request.app, record.name, study_rows)
    return Response(text, media_type="application/json")


@router.get("/api/studies/{study_id}/events", name="console_study_events")
async def study_events(request: Request, study_id: int) -> StreamingResponse:
    record = study_by_id(request, study_id)
    return event_stream(request, monitor_hub(request).watch(record.name))


__all__ = ["SNAPSHOT_PERIOD", "monitor_hub", "router"]
