"""One participant on the console: their page, and excluding them (kept in the data, flagged,
their counterbalancing slot released, a live trial of theirs ended)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Form, HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from sqlalchemy.orm import Session

from app.console import roles
from app.console import studies as records
from app.console.participant_details import participant_details
from app.data.base import utcnow
from app.data.repositories import study as study_repo
from app.data.repositories import trials as trials_repo
from app.data.state_machine import IllegalTransition
from app.data.study_models import ParticipantStatus
from app.web.auth import ExperimenterDep
from app.web.routes.console_base import (
    MAX_REASON,
    console_router,
    end_live_trial,
    read,
    reason_of,
    registry_of,
    render,
    require,
    write,
)

router = console_router()


@router.get("/participants/{code}", response_class=HTMLResponse, name="console_participant")
async def participant_page(request: Request, code: str, login: ExperimenterDep) -> HTMLResponse:
    registry = registry_of(request)
    if not 1 <= len(code) <= 64:
        raise HTTPException(404, "no such participant")
    data = await read(request, lambda s: participant_details(s, registry, code))
    if data is None:
        raise HTTPException(404, "no such participant")
    role = await require(request, login, data["study"], roles.WATCH)
    if not roles.sees_identifiers(role):
        data = {**data, "prolific_pid": None, "params": None}
    return render(request, "console/participant.html", {"p": data})


async def _study_of(request: Request, code: str) -> str:
    def query(s: Session) -> str | None:
        return study_repo.study_of_code(s, code)

    study = await read(request, query) if 1 <= len(code) <= 64 else None
    if study is None:
        raise HTTPException(404, "no such participant")
    return study


@router.post("/participants/{code}/exclude", name="console_exclude")
async def exclude(
    request: Request,
    code: str,
    login: ExperimenterDep,
    reason: Annotated[str, Form(max_length=MAX_REASON * 2)] = "",
) -> Response:
    """Exclude a participant: kept in the data, flagged, their counterbalancing slot released
    (the study counts only completed and active participants); a live trial of theirs ends."""
    await require(request, login, await _study_of(request, code), roles.ACT)
    why = reason_of(reason)

    def run() -> tuple[str, str | None] | IllegalTransition | None:
        with request.app.state.live.sessions.begin() as s:
            row = study_repo.participant_anywhere(s, code)
            if row is None:
                return None
            before = row.status
            if before == ParticipantStatus.EXCLUDED and row.excluded:
                return before, None
            try:
                study_repo.exclude_participant(s, row.id, at=utcnow())
            except IllegalTransition as exc:  # a withdrawn participant stays withdrawn
                return exc
            records.log_action(
                s, who=login.email, action="participant excluded", target_kind="participant",
                target=code, study=row.study, reason=why, data={"from": before},
            )  # fmt: skip
            newest = study_repo.newest_trial_id(s, row.id)
            token = None
            if newest is not None:
                t = trials_repo.latest_trial_by_id(s, newest)
                token = t.token if t is not None else None
            return before, token

    done = await write(request, run)
    if done is None:
        raise HTTPException(404, "no such participant")
    if isinstance(done, IllegalTransition):
        raise HTTPException(409, str(done))
    _, token = done
    await end_live_trial(request, token, f"participant excluded by {login.email}: {why}")
    return RedirectResponse(f"/console/participants/{code}", status_code=303)


__all__ = ["router"]
