"""The experimenter console (all behind login): studies, the live monitor, a trial's live view,
a participant's page, and the actions on them (each logged with who, when and why).

Pages are server-rendered; the monitor and the trial view are fed by server-sent events
(``/console/api/.../events``), one JSON snapshot per second (per half second for a trial),
computed once per study however many experimenters watch.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, File, Form, HTTPException, Request, UploadFile
from fastapi.responses import HTMLResponse, RedirectResponse, Response, StreamingResponse
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.console import studies as records
from app.console import trial_details as details
from app.console.monitor import MonitorHub, study_rows, study_snapshot
from app.console.registry import StudyRegistry
from app.console.studies import StudyError, StudyRecord
from app.data.base import utcnow
from app.data.models import LIVE_STATUSES, TrialStatus
from app.data.repositories import trials as trials_repo
from app.data.study_models import (
    ParticipantStatus,
    StudyParticipant,
    StudyTransition,
    StudyTrial,
    SurveyAnswer,
)
from app.live import protocol as wire
from app.live.connection import CLOSE_TRIAL_CLOSED
from app.study.flow import Flow
from app.study.protocol import ProtocolError
from app.web.auth import GUARD, ExperimenterDep
from app.web.templating import templates

router = APIRouter(prefix="/console", tags=["console"], dependencies=[GUARD])

SNAPSHOT_PERIOD = 1.0  # s between monitor updates (the issue asks for < 2 s)
TRIAL_PERIOD = 0.5  # s between trial-view updates
MAX_UPLOAD = records.MAX_PROTOCOL_BYTES
MAX_REASON = 500


def render(request: Request, name: str, context: dict[str, Any], status: int = 200) -> HTMLResponse:
    context = {"csrf_token": request.state.csrf_token, **context}
    return templates.TemplateResponse(request, name, context, status_code=status)


def _registry(request: Request) -> StudyRegistry:
    return request.app.state.studies


def _study(request: Request, study_id: int) -> StudyRecord:
    for record in _registry(request).records.values():
        if record.id == study_id:
            return record
    raise HTTPException(404, "no such study")


def _reason(text: str) -> str:
    text = (text or "").strip()
    if not text:
        raise HTTPException(422, "say why (the reason is kept in the actions log)")
    return text[:MAX_REASON]


async def _write(request: Request, fn: Any) -> Any:
    return await request.app.state.live.writer.run_sync(fn)


async def _read(request: Request, fn: Any) -> Any:
    return await request.app.state.live.read(fn)


# -- studies -------------------------------------------------------------------------------
async def _home(request: Request, *, error: str | None = None, status: int = 200) -> HTMLResponse:
    registry = _registry(request)

    def query(s: Session) -> dict[str, dict[str, int]]:
        names = set(registry.records) | set(
            s.scalars(select(StudyParticipant.study).distinct()).all()
        )
        return {name: records.counts_by_status(s, name) for name in names}

    counts = await _read(request, query)
    studies = sorted(registry.records.values(), key=lambda r: (not r.is_default, r.id))
    # data of studies without a record (a database from before studies were records)
    unrecorded = sorted(name for name in counts if name not in registry.records)
    return render(
        request,
        "console/home.html",
        {
            "studies": studies,
            "unrecorded": unrecorded,
            "counts": counts,
            "shipped": records.shipped_protocols(),
            "error": error,
        },
        status=status,
    )


@router.get("", response_class=HTMLResponse, name="console_home")
async def home(request: Request) -> HTMLResponse:
    return await _home(request)


@router.post("/studies", name="console_create_study")
async def create_study(
    request: Request,
    login: ExperimenterDep,
    protocol_file: Annotated[UploadFile | None, File()] = None,
    shipped: Annotated[str, Form(max_length=255)] = "",
    target_completers: Annotated[str, Form(max_length=10)] = "",
) -> Response:
    """A study from an uploaded protocol file or one of `study_protocols/`."""
    try:
        if protocol_file is not None and protocol_file.filename:
            raw = await protocol_file.read(MAX_UPLOAD + 1)
            source = protocol_file.filename[:200]
            if len(raw) > MAX_UPLOAD:
                raise ProtocolError(source, None, f"larger than {MAX_UPLOAD // 1000} kB")
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise ProtocolError(source, None, "the file is not UTF-8 text") from None
        elif shipped:
            if shipped not in records.shipped_protocols():
                raise StudyError(f"no protocol {shipped!r} in study_protocols/")
            text, source = records.read_protocol_file(f"study_protocols/{shipped}")
            source = f"study_protocols/{shipped}"
        else:
            raise StudyError("choose a protocol file to upload or one of study_protocols/")
        target = int(target_completers) if target_completers.strip() else None
    except (ProtocolError, StudyError) as exc:
        return await _home(request, error=str(exc), status=422)
    except ValueError:
        return await _home(request, error="the target must be a whole number", status=422)

    def run() -> StudyRecord:
        with request.app.state.live.sessions.begin() as s:
            record = records.create_study(
                s, text=text, source=source, created_by=login.email, target_completers=target
            )
            records.log_action(
                s, who=login.email, action="study created", target_kind="study",
                target=record.slug, study=record.name, reason=f"from {source}",
            )  # fmt: skip
            return record

    try:
        record = await _write(request, run)
    except (ProtocolError, StudyError) as exc:
        return await _home(request, error=str(exc), status=422)
    _registry(request).update(record)
    return RedirectResponse(f"/console/studies/{record.id}", status_code=303)


@router.get("/studies/{study_id}", response_class=HTMLResponse, name="console_study")
async def study_page(request: Request, study_id: int) -> HTMLResponse:
    record = _study(request, study_id)
    actions = await _read(request, lambda s: records.actions_of(s, study=record.name))
    base = str(request.base_url).rstrip("/")
    return render(
        request,
        "console/study.html",
        {
            "study": record,
            "actions": actions,
            "share_link": base + record.link,
            "protocol": record.protocol(),
        },
    )


@router.post("/studies/{study_id}/status", name="console_study_status")
async def study_status(
    request: Request,
    study_id: int,
    login: ExperimenterDep,
    status: Annotated[str, Form(max_length=16)],
    reason: Annotated[str, Form(max_length=MAX_REASON * 2)] = "",
) -> Response:
    record = _study(request, study_id)
    why = _reason(reason)

    def run() -> StudyRecord:
        with request.app.state.live.sessions.begin() as s:
            return records.set_status(s, record.id, status, who=login.email, reason=why)

    try:
        updated = await _write(request, run)
    except StudyError as exc:
        raise HTTPException(409, str(exc)) from None
    _registry(request).update(updated)
    return RedirectResponse(f"/console/studies/{study_id}", status_code=303)


@router.post("/studies/{study_id}/target", name="console_study_target")
async def study_target(
    request: Request,
    study_id: int,
    login: ExperimenterDep,
    target_completers: Annotated[str, Form(max_length=10)] = "",
    reason: Annotated[str, Form(max_length=MAX_REASON * 2)] = "",
) -> Response:
    record = _study(request, study_id)
    why = _reason(reason)
    try:
        target = int(target_completers) if target_completers.strip() else None
    except ValueError:
        raise HTTPException(422, "the target must be a whole number") from None

    def run() -> StudyRecord:
        with request.app.state.live.sessions.begin() as s:
            return records.set_target(s, record.id, target, who=login.email, reason=why)

    try:
        updated = await _write(request, run)
    except StudyError as exc:
        raise HTTPException(422, str(exc)) from None
    _registry(request).update(updated)
    return RedirectResponse(f"/console/studies/{study_id}", status_code=303)


# -- the live monitor ----------------------------------------------------------------------
def monitor_hub(request: Request) -> MonitorHub:
    hub = getattr(request.app.state, "monitor_hub", None)
    if hub is None:
        app = request.app

        async def produce(name: str) -> dict[str, Any]:
            registry: StudyRegistry = app.state.studies
            service = registry.by_name[name]
            rows = await app.state.live.read(lambda s: study_rows(s, name))
            return study_snapshot(
                service.protocol, rows, app.state.live.rooms, record=registry.records[name]
            )

        hub = MonitorHub(produce, period=SNAPSHOT_PERIOD)
        request.app.state.monitor_hub = hub
    return hub


async def _sse(request: Request, values: AsyncIterator[Any]) -> AsyncIterator[bytes]:
    try:
        async for value in values:
            if await request.is_disconnected():
                break
            yield b"data: " + json.dumps(value, default=str).encode() + b"\n\n"
    finally:
        await values.aclose()  # type: ignore[attr-defined]


def _stream(request: Request, values: AsyncIterator[Any]) -> StreamingResponse:
    return StreamingResponse(
        _sse(request, values),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
    )


@router.get("/api/studies/{study_id}/snapshot", name="console_study_snapshot")
async def study_snapshot_json(request: Request, study_id: int) -> dict[str, Any]:
    record = _study(request, study_id)
    hub = monitor_hub(request)
    return await hub.produce(record.name)


@router.get("/api/studies/{study_id}/events", name="console_study_events")
async def study_events(request: Request, study_id: int) -> StreamingResponse:
    record = _study(request, study_id)
    return _stream(request, monitor_hub(request).watch(record.name))


# -- one trial -----------------------------------------------------------------------------
async def _trial(request: Request, token: str) -> dict[str, Any]:
    if not 8 <= len(token) <= 64:
        raise HTTPException(404, "no such trial")

    def query(s: Session) -> dict[str, Any] | None:
        trial = trials_repo.trial_by_token(s, token)
        if trial is None:
            return None
        return details.trial_details(s, trials_repo.latest_trial(s, trial))

    found = await _read(request, query)
    if found is None:
        raise HTTPException(404, "no such trial")
    return found


def _live_state(request: Request, token: str) -> dict[str, Any] | None:
    room = request.app.state.live.room(token)
    if room is None:
        return None
    return {"status": str(room.status), "connected": len(room.connections),
            "state": room.game.full_state()}  # fmt: skip


@router.get("/trials/{token}", response_class=HTMLResponse, name="console_trial")
async def trial_page(request: Request, token: str) -> HTMLResponse:
    trial = await _trial(request, token)
    return render(request, "console/trial.html", {"trial": trial})


@router.get("/api/trials/{token}", name="console_trial_details")
async def trial_json(request: Request, token: str) -> dict[str, Any]:
    """The whole trial, hidden state included: condition, autonomy, trust windows, messages."""
    trial = await _trial(request, token)
    trial["live"] = _live_state(request, trial["token"])
    return trial


async def _trial_updates(request: Request, token: str) -> AsyncIterator[dict[str, Any]]:
    """The live state every half second; new windows and messages as they are committed."""
    trial = await _trial(request, token)
    yield {**trial, "live": _live_state(request, trial["token"]), "full": True}
    last_window = max((w["id"] for w in trial["windows"]), default=0)
    last_message = max((m["id"] for m in trial["messages"]), default=0)
    trial_id_query = trial["token"]
    while True:
        await asyncio.sleep(TRIAL_PERIOD)

        def query(s: Session, lw: int = last_window, lm: int = last_message) -> dict[str, Any]:
            t = trials_repo.trial_by_token(s, trial_id_query)
            assert t is not None
            outcome = trials_repo.outcome_of(s, t.id)
            return {
                "status": t.status,
                "time": t.time,
                "windows": details.window_rows(s, t.id, after_id=lw),
                "messages": details.message_rows(s, t.id, after_id=lm),
                "autonomy": details.autonomy_rows(s, t.id),
                "outcome": None
                if outcome is None
                else {
                    "success": outcome.success,
                    "reason": outcome.reason,
                    "time": outcome.time,
                    "commands": outcome.n_commands,
                },
            }

        update = await _read(request, query)
        last_window = max((w["id"] for w in update["windows"]), default=last_window)
        last_message = max((m["id"] for m in update["messages"]), default=last_message)
        yield {**update, "live": _live_state(request, trial_id_query)}


@router.get("/api/trials/{token}/events", name="console_trial_events")
async def trial_events(request: Request, token: str) -> StreamingResponse:
    await _trial(request, token)  # 404 before the stream starts
    return _stream(request, _trial_updates(request, token))


@router.post("/trials/{token}/end", name="console_end_trial")
async def end_trial(
    request: Request,
    token: str,
    login: ExperimenterDep,
    reason: Annotated[str, Form(max_length=MAX_REASON * 2)] = "",
) -> Response:
    """End a stuck trial: marked invalid with the reason; the participant moves on."""
    why = _reason(reason)
    trial = await _trial(request, token)
    room = request.app.state.live.room(trial["token"])
    if room is None or room.status not in LIVE_STATUSES:
        raise HTTPException(409, f"this trial is {trial['status']}, not running")
    room.transition(TrialStatus.INVALID, f"ended by experimenter {login.email}: {why}")
    room.broadcast(
        wire.dump(wire.ErrorMessage(code=wire.TRIAL_CLOSED, message="this trial was ended"))
    )
    room.close_all(CLOSE_TRIAL_CLOSED)

    def run() -> None:
        with request.app.state.live.sessions.begin() as s:
            records.log_action(
                s, who=login.email, action="trial ended", target_kind="trial",
                target=trial["token"], study=trial["study"], reason=why,
                data={"participant": trial["participant"], "status": trial["status"]},
            )  # fmt: skip

    await _write(request, run)
    return RedirectResponse(f"/console/trials/{trial['token']}", status_code=303)


# -- one participant -----------------------------------------------------------------------
def _participant_page_data(s: Session, registry: StudyRegistry, code: str) -> dict[str, Any] | None:
    row = s.scalar(select(StudyParticipant).where(StudyParticipant.code == code))
    if row is None:
        return None
    service = registry.by_name.get(row.study)
    pages = Flow(service.protocol, row.condition_order).pages if service is not None else []
    moves = list(
        s.scalars(
            select(StudyTransition)
            .where(StudyTransition.participant_id == row.id)
            .order_by(StudyTransition.at, StudyTransition.id)
        )
    )
    now = utcnow()
    timeline = []
    for i, m in enumerate(moves):
        end = moves[i + 1].at if i + 1 < len(moves) else None
        spent = ((end or now) - m.at) if end is not None else None
        timeline.append(
            {
                "page": m.page,
                "position": m.to_position,
                "reason": m.reason,
                "at": m.at,
                "spent_s": round(spent.total_seconds(), 1) if spent is not None else None,
                "current": end is None,
            }
        )
    trials = []
    for st in s.scalars(
        select(StudyTrial).where(StudyTrial.participant_id == row.id).order_by(StudyTrial.id)
    ):
        t = trials_repo.latest_trial_by_id(s, st.trial_id)
        if t is None:
            continue
        outcome = trials_repo.outcome_of(s, t.id)
        trials.append(
            {
                "token": t.token,
                "phase": st.phase,
                "condition": st.condition,
                "index": st.index,
                "strategy": st.strategy,
                "status": t.status,
                "status_reason": t.status_reason,
                "success": outcome.success if outcome else None,
                "reason": outcome.reason if outcome else None,
                "duration": round(outcome.time, 1) if outcome else None,
                "commands": outcome.n_commands if outcome else None,
                "live": t.status in {str(x) for x in LIVE_STATUSES},
            }
        )
    answers = [
        {
            "page": a.page,
            "kind": a.kind,
            "condition": a.condition,
            "trial": a.trial,
            "item": a.item,
            "value": a.value,
            "at": a.at,
        }
        for a in s.scalars(
            select(SurveyAnswer)
            .where(SurveyAnswer.participant_id == row.id)
            .order_by(SurveyAnswer.position, SurveyAnswer.id)
        )
    ]
    page = pages[row.position].slug if 0 <= row.position < len(pages) else "?"
    return {
        "code": row.code,
        "study": row.study,
        "study_id": service.record.id if service is not None and service.record else None,
        "status": row.status,
        "excluded": row.excluded,
        "prolific_pid": row.prolific_pid,
        "params": row.params,
        "condition_order": row.condition_order,
        "order_row": row.order_row,
        "page": page,
        "reported_trust": row.reported_trust,
        "grounding": row.grounding,
        "timeline": timeline,
        "trials": trials,
        "answers": answers,
        "actions": records.actions_of(s, target=row.code),
        "created_at": row.created_at,
    }


@router.get("/participants/{code}", response_class=HTMLResponse, name="console_participant")
async def participant_page(request: Request, code: str) -> HTMLResponse:
    registry = _registry(request)
    data = await _read(request, lambda s: _participant_page_data(s, registry, code))
    if data is None:
        raise HTTPException(404, "no such participant")
    return render(request, "console/participant.html", {"p": data})


@router.post("/participants/{code}/exclude", name="console_exclude")
async def exclude(
    request: Request,
    code: str,
    login: ExperimenterDep,
    reason: Annotated[str, Form(max_length=MAX_REASON * 2)] = "",
) -> Response:
    """Exclude a participant: kept in the data, flagged, their counterbalancing slot released
    (the study counts only completed and active participants); a live trial of theirs ends."""
    why = _reason(reason)

    def run() -> tuple[str, str | None] | None:
        with request.app.state.live.sessions.begin() as s:
            row = s.scalar(select(StudyParticipant).where(StudyParticipant.code == code))
            if row is None:
                return None
            before = row.status
            if before == ParticipantStatus.EXCLUDED and row.excluded:
                return before, None
            row.status = ParticipantStatus.EXCLUDED
            row.excluded = True
            row.updated_at = utcnow()
            records.log_action(
                s, who=login.email, action="participant excluded", target_kind="participant",
                target=code, study=row.study, reason=why, data={"from": before},
            )  # fmt: skip
            newest = s.scalar(
                select(StudyTrial.trial_id)
                .where(StudyTrial.participant_id == row.id)
                .order_by(StudyTrial.id.desc())
                .limit(1)
            )
            token = None
            if newest is not None:
                t = trials_repo.latest_trial_by_id(s, newest)
                token = t.token if t is not None else None
            return before, token

    done = await _write(request, run)
    if done is None:
        raise HTTPException(404, "no such participant")
    _, token = done
    room = request.app.state.live.room(token) if token else None
    if room is not None and room.status in LIVE_STATUSES:
        room.transition(TrialStatus.INVALID, f"participant excluded by {login.email}: {why}")
        room.broadcast(
            wire.dump(wire.ErrorMessage(code=wire.TRIAL_CLOSED, message="this trial was ended"))
        )
        room.close_all(CLOSE_TRIAL_CLOSED)
    return RedirectResponse(f"/console/participants/{code}", status_code=303)


__all__ = ["router"]
