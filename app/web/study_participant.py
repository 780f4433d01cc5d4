"""A participant's own pages: where they should be, the current page and its form, the trial
pages, the withdraw link and their summary once finished."""

from __future__ import annotations

import logging
from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, Response

from app.data.state_machine import IllegalTransition
from app.i18n import N_
from app.live.policy import END_REASON
from app.study.crowdsourcing import outcome_code
from app.study.flow import (
    AnswerError,
    FlowError,
    PageKind,
)
from app.study.service import ParticipantView, StudyService, UnknownParticipant
from app.study.withdrawal import trial_ids_of, withdraw
from app.web.deps import LimiterDep
from app.web.limits import RateLimiter
from app.web.study_common import (
    ServiceDep,
    ended_page,
    goodbye,
    message,
    page_limit,
    read_form,
    redirect,
    render_page,
    where_am_i,
)
from app.web.templating import templates
from app.web.urls import websocket_url

log = logging.getLogger(__name__)

router = APIRouter(tags=["study"])


async def _taking_part(
    request: Request, code: str, service: StudyService, limiter: RateLimiter | None = None
) -> ParticipantView | Response:
    """The participant of ``code`` if they are still taking part, else the page to answer with:
    ``limiter``'s refusal, the unknown-code page, or the goodbye of one who withdrew."""
    if limiter is not None and (limited := page_limit(request, limiter)) is not None:
        return limited
    try:
        p = await service.participant(code)
    except UnknownParticipant as exc:
        return message(request, N_("Unknown participant"), _said(exc), status=404)
    if p.status == "withdrawn":
        return ended_page(request, service, p)
    if p.status == "dropped":
        disconnected = await service.ended_by_disconnect(p)
        return ended_page(request, service, p, disconnected=disconnected)
    if service.expired(p) is not None:
        await service.time_out_idle(p.code)
        return ended_page(request, service, await service.participant(code))
    return p


@router.get("/p/{code}", name="study_where")
async def where(request: Request, code: str, service: ServiceDep, limiter: LimiterDep) -> Response:
    p = await _taking_part(request, code, service, limiter)
    if isinstance(p, Response):
        return p
    return redirect(p.url)


def _said(exc: Exception) -> str:
    """What a refusal says, as it was raised (an English text or `Message` the page shows in
    its language): ``str(exc)`` would lose a `Message`'s template."""
    said = exc.args[0] if exc.args else ""
    return said if isinstance(said, str) else str(exc)


def _position(text: str) -> int:
    return int(text) if text.isascii() and text.isdigit() and len(text) < 6 else -1


@router.get("/p/{code}/{position}/{slug}", name="study_page")
async def show(
    request: Request, code: str, position: str, slug: str, service: ServiceDep,
    limiter: LimiterDep,
) -> Response:  # fmt: skip
    p = await _taking_part(request, code, service, limiter)
    if isinstance(p, Response):
        return p
    if not p.flow.is_current(p.state, _position(position), slug):
        return redirect(p.url)
    if p.page.kind is PageKind.TRIAL or p.flow.practice_playing(p.state):
        return await _trial_page(request, service, p)
    return render_page(request, service, p)


async def _trial_page(request: Request, service: StudyService, p: ParticipantView) -> Response:
    async with service.lock(p.code):
        p = await service.participant(p.code)
        if not (p.page.kind is PageKind.TRIAL or p.flow.practice_playing(p.state)):
            return redirect(p.url)
        trial = await service.trial_for_page(p)
        if trial is None:
            return message(
                request,
                N_("The study is busy"),
                N_(
                    "All places for games are taken at the moment. Please reload this page "
                    "in a minute; your progress is kept."
                ),
                status=503,
                link=p.url,
            )
        if trial.status == "invalid" and trial.status_reason == END_REASON:
            # the disconnect policy ended the participation (if its hook has not yet)
            outcome = (trial.on_disconnect or {}).get("outcome") or "timed_out"
            await service.end_after_disconnect(trial.id, outcome)
            p = await service.participant(p.code)
            if p.status != "active":
                return ended_page(request, service, p, disconnected=True)
        if service.trial_closed(trial):
            missed = await service.missed_questions(trial.id)
            new = p.flow.trial_finished(p.state, p.state.position, missed)
            reason = f"trial {trial.status}" + (f", {missed} question(s) missed" if missed else "")
            p = await service.save(p, new, reason=reason)
            return redirect(p.url)
    context = {
        "trial_token": trial.token,
        "ws_url": websocket_url(request, "trial_socket", trial_token=trial.token),
        "next_url": f"/p/{p.code}",
        "study_page": p.page.slug,
        "withdraw_url": f"/p/{p.code}/withdraw",
        "where": where_am_i(service.protocol, p),
        "interaction_url": f"/p/{p.code}/interactions",
        "min_viewport": service.protocol.admission.min_viewport,
    }
    return templates.TemplateResponse(request, "play.html", context)


@router.post("/p/{code}/{position}/{slug}", name="study_submit")
async def submit(
    request: Request, code: str, position: str, slug: str, service: ServiceDep,
    limiter: LimiterDep,
) -> Response:  # fmt: skip
    p = await _taking_part(request, code, service, limiter)
    if isinstance(p, Response):
        return p
    form = await read_form(request)
    if form is None:
        return message(request, N_("Too much data"), N_("The form is too large."), status=413)
    async with service.lock(code):
        p = await service.participant(code)
        if not p.flow.is_current(p.state, _position(position), slug):
            return message(
                request,
                N_("That page is over"),
                N_(
                    "You cannot go back to or skip ahead to another page of the study; your "
                    "answers on that page were not saved. Please continue where you are."
                ),
                status=409,
                link=p.url,
            )
        try:
            sub = p.flow.submit(p.state, p.state.position, form)
        except AnswerError as exc:
            return render_page(request, service, p, errors=exc.errors, values=form, status=422)
        except FlowError as exc:
            return message(request, N_("Not possible here"), _said(exc), status=409, link=p.url)
        extra: dict[str, Any] = {}
        if sub.reported_trust is not None:
            extra["reported_trust"] = sub.reported_trust
            extra["grounding"] = await service.ground(p, sub.reported_trust)
        try:
            p = await service.save(
                p,
                sub.state,
                reason=f"submitted {p.page.kind.value}",
                answers=sub.answers,
                extra=extra,
                trial=sub.trial,
            )
        except FlowError as exc:
            return message(request, N_("Already saved"), _said(exc), status=409, link=p.url)
    return redirect(p.url)


@router.get("/p/{code}/withdraw", response_class=HTMLResponse, name="study_withdraw")
async def withdraw_page(request: Request, code: str, service: ServiceDep) -> Response:
    """The withdraw link of every study page: a confirmation first."""
    p = await _taking_part(request, code, service)
    if isinstance(p, Response):
        return p
    w = service.protocol.withdrawal
    context = {"code": p.code, "text": w.confirm, "deletes": w.data == "delete"}
    return templates.TemplateResponse(request, "study/withdraw.html", context)


@router.post("/p/{code}/withdraw", name="study_withdraw_confirm")
async def withdraw_confirm(request: Request, code: str, service: ServiceDep) -> Response:
    try:
        p = await service.participant(code)
    except UnknownParticipant as exc:
        return message(request, N_("Unknown participant"), _said(exc), status=404)
    if p.status != "withdrawn":
        delete_data = service.protocol.withdrawal.data == "delete"
        code_shown = outcome_code(service.protocol, "withdrawn", None)

        def run() -> list[int]:
            with service.manager.sessions.begin() as s:
                try:
                    return withdraw(s, p.id, delete_data=delete_data, code=code_shown)
                except IllegalTransition:  # withdrawn meanwhile (another tab): nothing to do
                    return []

        manager = service.manager
        async with service.lock(code):
            # their games first, wherever they are hosted (another worker, under shared
            # hosting), and their last ticks committed: nothing of a game still running may
            # land after the erasure of its logs
            ids = await manager.read(lambda s: trial_ids_of(s, p.id))
            await manager.stop_trials(ids, "participant withdrew", notify=False)
            if delete_data and not await manager.stopped_for_good(ids):
                return message(
                    request,
                    N_("Please try again in a minute"),
                    N_(
                        "Your game could not be stopped just now, so nothing was changed yet. "
                        "Please try again in a minute."
                    ),
                    status=503,
                    link=f"/p/{code}/withdraw",
                    headers={"Retry-After": "60"},
                )
            await manager.writer.run_sync(run)
        p = await service.participant(code)
    return goodbye(request, service, p)


MAX_INTERACTION_BYTES = 16_384


@router.post("/p/{code}/interactions", name="study_interactions")
async def interactions(
    request: Request, code: str, service: ServiceDep, limiter: LimiterDep
) -> Response:
    """A batch of the page's interaction events (JSON ``{"events": [...]}``): 204 when stored;
    a bad batch is 422 with the reason and nothing of it is stored; 410 once the participation
    has ended (nothing more is recorded)."""
    import json

    from fastapi.responses import JSONResponse

    from app.study.interactions import BadBatch, parse_batch

    if (limited := page_limit(request, limiter)) is not None:
        return limited
    body = await request.body()
    if len(body) > MAX_INTERACTION_BYTES:
        return JSONResponse({"detail": "the batch is too large"}, status_code=413)
    try:
        p = await service.participant(code)
    except UnknownParticipant as exc:
        return JSONResponse({"detail": str(exc)}, status_code=404)
    if p.status != "active":
        return JSONResponse({"detail": "the participation has ended"}, status_code=410)
    try:
        events = parse_batch(json.loads(body or b"null"))
    except (ValueError, BadBatch) as exc:
        return JSONResponse({"detail": f"not stored: {exc}"}, status_code=422)
    if events:
        await service.log_interactions(p, events)
    return Response(status_code=204)


@router.get("/api/study/participants/{code}", name="study_participant_summary")
async def participant_summary(code: str, service: ServiceDep) -> dict[str, Any]:
    """The participant's own summary (their code is the credential): trials, outcomes, the
    condition order. Only once they have finished: it names the conditions, which participants
    see only under neutral labels until the debrief explains them."""
    from fastapi import HTTPException

    try:
        p = await service.participant(code)
    except UnknownParticipant:
        raise HTTPException(404, "no such participant") from None
    if p.status == "active":
        raise HTTPException(403, "available once the study is finished")
    return await service.summary(p)


__all__ = ["router"]
