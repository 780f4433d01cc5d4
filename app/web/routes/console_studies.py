"""The console's studies: the list, creating a study from a protocol file, a study's page, and
changing its status or target (each change logged with who, when and why)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

from fastapi import File, Form, HTTPException, Request, UploadFile
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from sqlalchemy import select
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from app.console import studies as records
from app.console.studies import StudyError, StudyRecord
from app.data.study_models import StudyParticipant
from app.study.protocol import OUTCOME_NAMES, PROTOCOL_DIR, ProtocolError
from app.study.protocol.isolated import check_isolated
from app.web.auth import ExperimenterDep
from app.web.routes.console_base import (
    MAX_REASON,
    console_router,
    read,
    reason_of,
    registry_of,
    render,
    study_by_id,
    write,
)

router = console_router()

MAX_UPLOAD = records.MAX_PROTOCOL_BYTES


async def _home(request: Request, *, error: str | None = None, status: int = 200) -> HTMLResponse:
    registry = registry_of(request)

    def query(s: Session) -> dict[str, dict[str, int]]:
        names = set(registry.records) | set(
            s.scalars(select(StudyParticipant.study).distinct()).all()
        )
        return {name: records.counts_by_status(s, name) for name in names}

    counts = await read(request, query)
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
            text, source = records.read_protocol_file(PROTOCOL_DIR / shipped)
            source = f"study_protocols/{shipped}"
        else:
            raise StudyError("choose a protocol file to upload or one of study_protocols/")
        target = int(target_completers) if target_completers.strip() else None
    except (ProtocolError, StudyError) as exc:
        return await _home(request, error=str(exc), status=422)
    except ValueError:
        return await _home(request, error="the target must be a whole number", status=422)
    try:  # checked in a process of its own, with a time limit: not in the writer's thread
        protocol = await run_in_threadpool(check_isolated, text, source)
    except ProtocolError as exc:
        return await _home(request, error=str(exc), status=422)

    def run() -> StudyRecord:
        with request.app.state.live.sessions.begin() as s:
            record = records.create_study(
                s, text=text, source=source, created_by=login.email, target_completers=target,
                protocol=protocol,
            )  # fmt: skip
            records.log_action(
                s, who=login.email, action="study created", target_kind="study",
                target=record.slug, study=record.name, reason=f"from {source}",
            )  # fmt: skip
            return record

    try:
        record = await write(request, run)
    except (ProtocolError, StudyError) as exc:
        return await _home(request, error=str(exc), status=422)
    registry_of(request).update(record)
    return RedirectResponse(f"/console/studies/{record.id}", status_code=303)


@router.get("/studies/{study_id}", response_class=HTMLResponse, name="console_study")
async def study_page(request: Request, study_id: int) -> HTMLResponse:
    record = study_by_id(request, study_id)
    actions = await read(request, lambda s: records.actions_of(s, study=record.name))
    base = str(request.base_url).rstrip("/")
    return render(
        request,
        "console/study.html",
        {
            "study": record,
            "actions": actions,
            "share_link": base + record.link,
            "protocol": record.protocol(),
            "outcome_names": OUTCOME_NAMES,
        },
    )


async def _change_study(
    request: Request, record: StudyRecord, change: Callable[[Session], StudyRecord], refused: int
) -> Response:
    """Apply ``change`` to the study (it logs who, when and why); a refusal answers
    ``refused`` with the reason and changes nothing."""

    def run() -> StudyRecord:
        with request.app.state.live.sessions.begin() as s:
            return change(s)

    try:
        updated = await write(request, run)
    except StudyError as exc:
        raise HTTPException(refused, str(exc)) from None
    registry_of(request).update(updated)
    return RedirectResponse(f"/console/studies/{record.id}", status_code=303)


@router.post("/studies/{study_id}/status", name="console_study_status")
async def study_status(
    request: Request,
    study_id: int,
    login: ExperimenterDep,
    status: Annotated[str, Form(max_length=16)],
    reason: Annotated[str, Form(max_length=MAX_REASON * 2)] = "",
) -> Response:
    """Open, pause or close the study (a closed study stays closed: 409)."""
    record = study_by_id(request, study_id)
    why = reason_of(reason)
    return await _change_study(
        request,
        record,
        lambda s: records.set_status(s, record.id, status, who=login.email, reason=why),
        refused=409,
    )


@router.post("/studies/{study_id}/target", name="console_study_target")
async def study_target(
    request: Request,
    study_id: int,
    login: ExperimenterDep,
    target_completers: Annotated[str, Form(max_length=10)] = "",
    reason: Annotated[str, Form(max_length=MAX_REASON * 2)] = "",
) -> Response:
    """Set or clear the study's target number of completers."""
    record = study_by_id(request, study_id)
    why = reason_of(reason)
    try:
        target = int(target_completers) if target_completers.strip() else None
    except ValueError:
        raise HTTPException(422, "the target must be a whole number") from None
    return await _change_study(
        request,
        record,
        lambda s: records.set_target(s, record.id, target, who=login.email, reason=why),
        refused=422,
    )


__all__ = ["router"]
