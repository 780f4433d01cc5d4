"""The console's studies: the list, creating a study from a protocol file, a study's page, and
changing its status or target (each change logged with who, when and why)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

from fastapi import File, Form, HTTPException, Request, UploadFile
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from app.console import roles
from app.console import studies as records
from app.console.accounts import LoginSession
from app.console.studies import StudyError, StudyRecord
from app.data.repositories import study_records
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
    require,
    study_by_id,
    write,
)

router = console_router()

MAX_UPLOAD = records.MAX_PROTOCOL_BYTES


async def _home(
    request: Request,
    login: LoginSession,
    *,
    error: str | None = None,
    status: int = 200,
) -> HTMLResponse:
    registry = registry_of(request)

    def query(s: Session) -> tuple[dict[str, dict[str, int]], dict[int, str]]:
        mine = {} if login.is_admin else roles.roles_of(s, login.experimenter_id)
        names = {n for n, r in registry.records.items() if login.is_admin or r.id in mine}
        if login.is_admin:
            names |= set(study_records.names_with_participants(s))
        return {name: records.counts_by_status(s, name) for name in names}, mine

    counts, mine = await read(request, query)
    studies = sorted(
        (r for r in registry.records.values() if login.is_admin or r.id in mine),
        key=lambda r: (not r.is_default, r.id),
    )
    # data of studies without a record (a database from before studies were records): admins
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
            "my_roles": {r.name: (roles.ADMIN if login.is_admin else mine[r.id]) for r in studies},
            "is_admin": login.is_admin,
        },
        status=status,
    )


@router.get("", response_class=HTMLResponse, name="console_home")
async def home(request: Request, login: ExperimenterDep) -> HTMLResponse:
    return await _home(request, login)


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
        return await _home(request, login, error=str(exc), status=422)
    except ValueError:
        return await _home(request, login, error="the target must be a whole number", status=422)
    try:  # checked in a process of its own, with a time limit: not in the writer's thread
        protocol = await run_in_threadpool(check_isolated, text, source)
    except ProtocolError as exc:
        return await _home(request, login, error=str(exc), status=422)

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
            roles.grant(s, study_id=record.id, email=login.email, role=roles.OWNER,
                        by=login.email)  # fmt: skip
            return record

    try:
        record = await write(request, run)
    except (ProtocolError, StudyError) as exc:
        return await _home(request, login, error=str(exc), status=422)
    registry_of(request).update(record)
    return RedirectResponse(f"/console/studies/{record.id}", status_code=303)


@router.get("/studies/{study_id}", response_class=HTMLResponse, name="console_study")
async def study_page(request: Request, study_id: int, login: ExperimenterDep) -> HTMLResponse:
    record = study_by_id(request, study_id)
    role = await require(request, login, record.name, roles.WATCH)
    actions = await read(request, lambda s: records.actions_of(s, study=record.name))
    members = await read(request, lambda s: roles.members(s, record.id))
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
            "members": members,
            "role_names": roles.ROLES,
            "my_role": role,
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
    await require(request, login, record.name, roles.MANAGE)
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
    await require(request, login, record.name, roles.MANAGE)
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


@router.post("/studies/{study_id}/members", name="console_study_members")
async def study_members(
    request: Request,
    study_id: int,
    login: ExperimenterDep,
    email: Annotated[str, Form(max_length=254)],
    role: Annotated[str, Form(max_length=16)],
) -> Response:
    """Give an account a role in the study (``role=none`` takes its role away); logged."""
    record = study_by_id(request, study_id)
    await require(request, login, record.name, roles.MANAGE)

    def run() -> None:
        with request.app.state.live.sessions.begin() as s:
            if role == "none":
                before = roles.revoke(s, study_id=record.id, email=email)
                what, data = "role removed", {"role": before}
            else:
                roles.grant(s, study_id=record.id, email=email, role=role, by=login.email)
                what, data = "role given", {"role": role}
            records.log_action(
                s, who=login.email, action=what, target_kind="account",
                target=email.strip().lower()[:64], study=record.name, reason=f"{role}",
                data=data,
            )  # fmt: skip

    try:
        await write(request, run)
    except roles.RoleError as exc:
        raise HTTPException(422, str(exc)) from None
    return RedirectResponse(f"/console/studies/{record.id}", status_code=303)


__all__ = ["router"]
