"""Participant pages of the study (SPEC §5): entry link, one URL per page, forms, trials.

- ``GET /study?PROLIFIC_PID=..&STUDY_ID=..&SESSION_ID=..`` — the link to share: the consent
  page (stores nothing), or the page of the participant of this PROLIFIC_PID.
- ``POST /study?..`` — the consent form: the participant is created with their consent.
- ``GET /p/{code}`` — redirects to where participant `code` should be.
- ``GET /p/{code}/{position}/{slug}`` — the page, if it is the current one; any other is
  redirected to the current one (oTree's `_url_i_should_be_on`).
- ``POST /p/{code}/{position}/{slug}`` — the page's form. For another page: 409 and nothing
  changes; an out-of-range or missing answer: 422, the page again with the errors, nothing saved.

Trial pages (practice, main) show ``play.html`` for a trial created on the first visit; the
page moves on when the participant comes back after the trial ended (the
result screen's Continue link is ``/p/{code}``).
"""

from __future__ import annotations

import logging
import urllib.parse
from typing import Annotated, Any

from fastapi import APIRouter, Depends, FastAPI, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from starlette.requests import HTTPConnection

from app.console.studies import counts_by_status
from app.constants import ROBOTS
from app.data.models import LIVE_STATUSES, TrialStatus
from app.live.connection import CLOSE_TRIAL_CLOSED
from app.study.flow import (
    AnswerError,
    Flow,
    FlowError,
    PageKind,
    completion_url,
    condition_orders,
    entry_params,
)
from app.study.protocol import Protocol, ProtocolError, load_protocol
from app.study.service import ParticipantView, StudyService, UnknownParticipant
from app.study.withdrawal import withdraw
from app.web.deps import LimiterDep
from app.web.errors import Action, message_page
from app.web.limits import client_key, too_many
from app.web.templating import templates
from app.web.urls import websocket_url

log = logging.getLogger(__name__)

router = APIRouter(tags=["study"])

MAX_FORM_FIELDS = 50
MAX_FORM_BYTES = 16_384


async def get_service(conn: HTTPConnection) -> StudyService:
    """The study of the request: by the participant's code, else by the link's study slug,
    else the default study (an unknown code then meets the default study's 404)."""
    registry = conn.app.state.studies
    code = conn.path_params.get("code")
    if code is not None:
        return await registry.for_code(code) or registry.default
    slug = conn.path_params.get("study_slug")
    if slug is not None:
        from fastapi import HTTPException

        service = registry.for_slug(slug)
        if service is None:
            raise HTTPException(404, "There is no study at this link. Please check the link.")
        return service
    return registry.default


ServiceDep = Annotated[StudyService, Depends(get_service)]


def apply_protocol(settings: Any) -> Any:
    """The server settings with the protocol's live knobs (explicit server flags win).

    Loads the protocol (``settings.protocol`` or the default) now, so a bad file stops the
    server before it starts, with file, line and reason.
    """
    from app.live.settings import LiveSettings

    try:
        protocol = load_protocol(settings.protocol)
    except ProtocolError as exc:  # the server must not start on a bad file: say where and why
        raise SystemExit(f"sartrust serve: {exc}") from None
    merged = protocol.live.model_dump()
    for key in settings.live.model_fields_set:  # set by an environment variable or a CLI flag
        merged[key] = getattr(settings.live, key)
    return settings.model_copy(update={"live": LiveSettings.model_validate(merged)})


def install(app: FastAPI, protocol: Protocol | None = None) -> None:
    """Register the study router and its protocol on `app`."""
    settings = app.state.settings
    if protocol is None:
        protocol = load_protocol(settings.protocol)
    app.state.protocol = protocol
    app.include_router(router)


# -- responses ---------------------------------------------------------------------------------
def _message(
    request: Request,
    title: str,
    text: str,
    *,
    status: int,
    link: str | None = None,
    headers: dict[str, str] | None = None,
) -> HTMLResponse:
    """The shared message page; `link` is the participant's current page ("Continue")."""
    actions = [Action("Continue where you are", link, primary=True)] if link else None
    return message_page(request, status, title, text, actions=actions, headers=headers)


def _redirect(url: str) -> RedirectResponse:
    return RedirectResponse(url, status_code=303)


def _page(
    request: Request,
    service: StudyService,
    p: ParticipantView,
    *,
    errors: dict[str, str] | None = None,
    values: dict[str, str] | None = None,
    status: int = 200,
) -> HTMLResponse:
    protocol = service.protocol
    page = p.page
    condition = protocol.condition(page.condition) if page.condition else None
    context: dict[str, Any] = {
        "p": protocol,
        "participant": p,
        "page": page,
        "kind": page.kind.value,
        "position": p.state.position,
        "action": p.url,
        "errors": errors or {},
        "values": values or {},
        "condition": condition,
        "labels": [protocol.condition(c).label for c in p.flow.condition_order],
        "robots": ROBOTS,
        "practice_done": p.state.practice_done,
        "practice_probe": p.flow.practice_probe_pending(p.state),
        "can_continue": p.state.practice_done < protocol.practice.max_trials,
        "can_stop": p.state.practice_done >= protocol.practice.min_trials,
        "page_number": p.state.position + 1,
        "page_count": len(p.flow.pages),
        "completion_code": p.completion_code,
        "redirect_url": completion_url(protocol, p.completion_code, p.params),
        "error_labels": _error_labels(protocol),
        "attention": next((c for c in protocol.attention_checks.items if c.id == page.item), None),
        "teams": _teams(protocol, p) if page.kind is PageKind.DEBRIEF else [],
    }
    return templates.TemplateResponse(request, "study/page.html", context, status_code=status)


_ORDINALS = ("first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth")


def _teams(protocol: Protocol, p: ParticipantView) -> list[dict[str, str]]:
    """The debrief's key: each team the participant met, in their order, and what it did."""
    out = []
    for n, cid in enumerate(p.flow.condition_order):
        c = protocol.condition(cid)
        when = _ORDINALS[n] if n < len(_ORDINALS) else f"as number {n + 1}"
        out.append({"id": c.id, "label": c.label, "when": when, "text": c.debrief_text})
    return out


def _error_labels(protocol: Protocol) -> dict[str, str]:
    labels = {"r1": "R1", "r2": "R2", "agree": "Consent", "preference": "Preference",
              "choice": "Practice", "age": "Age"}  # fmt: skip
    for item in (*protocol.surveys.fluency, *protocol.nasa_tlx.items):
        labels[item.id] = item.text
    for check in protocol.attention_checks.items:
        labels[check.id] = check.text
    for choice in protocol.demographics.choices:
        labels[choice.id] = choice.text
    return labels


# -- routes ------------------------------------------------------------------------------------
def _link_refused(request: Request, exc: AnswerError) -> HTMLResponse:
    problems = "; ".join(f"{name} {why}" for name, why in exc.errors.items())
    return _message(
        request,
        "This study link is not valid",
        f"The link you opened is incomplete or damaged ({problems}). Please open the study "
        "again from the site that sent you here (for example, from your Prolific dashboard); "
        "if that does not help, contact the researchers.",
        status=400,
    )


def _entry_action(request: Request, params: dict[str, str]) -> str:
    """The study link itself (``/study`` or ``/study/{slug}``), with its parameters."""
    return request.url.path + (f"?{urllib.parse.urlencode(params)}" if params else "")


def _visitor_consent(
    request: Request,
    service: StudyService,
    params: dict[str, str],
    *,
    errors: dict[str, str] | None = None,
    status: int = 200,
) -> HTMLResponse:
    """The consent page for a visitor who is not a participant yet (nothing is stored)."""
    protocol = service.protocol
    context: dict[str, Any] = {
        "p": protocol,
        "kind": "consent",
        "position": 0,
        "action": _entry_action(request, params),
        "errors": errors or {},
        "values": {},
        "page_number": 1,
        "page_count": len(Flow(protocol, condition_orders(protocol)[0]).pages),
        "error_labels": _error_labels(protocol),
    }
    return templates.TemplateResponse(request, "study/page.html", context, status_code=status)


@router.get("/study", response_class=HTMLResponse, name="study_entry")
async def entry(request: Request, service: ServiceDep) -> Response:
    """The study link: the consent page. Only agreeing makes the visitor a participant, so a
    link preview or a curious click stores nothing and holds no counterbalancing row."""
    try:
        params = entry_params(request.query_params.multi_items())
    except AnswerError as exc:
        return _link_refused(request, exc)
    pid = params.get("PROLIFIC_PID")
    if pid is not None and (known := await service.returning(pid)) is not None:
        return await _returning(request, service, known)
    refusal = await _not_recruiting(request, service)
    if refusal is not None:
        return refusal
    return _visitor_consent(request, service, params)


@router.post("/study", name="study_consent")
async def consent(request: Request, service: ServiceDep, limiter: LimiterDep) -> Response:
    """The visitor's consent: a participant is created, consent stored, in one transaction."""
    try:
        params = entry_params(request.query_params.multi_items())
    except AnswerError as exc:
        return _link_refused(request, exc)
    form = await _form(request)
    if form is None:
        return _message(request, "Too much data", "The form is too large.", status=413)
    try:
        service.consent(form)
    except AnswerError as exc:
        return _visitor_consent(request, service, params, errors=exc.errors, status=422)
    pid = params.get("PROLIFIC_PID")
    if pid is not None and (known := await service.returning(pid)) is not None:
        # a double click or a second tab: the same participant (in the browser that started)
        return await _returning(request, service, known)
    refusal = await _not_recruiting(request, service)
    if refusal is not None:
        return refusal
    retry = limiter.hit("study_entries", client_key(request))
    if retry is not None:  # per address: one client cannot use up the entries of everyone
        return too_many(request, limiter, "study_entries", retry, "new participants")
    if not service.admit():
        return _message(
            request,
            "Please try again in a minute",
            "Many people are joining right now, so nothing was saved yet. Please wait a "
            "minute, then press “Try again” and agree once more.",
            status=503,
            headers={"Retry-After": "60"},
        )
    p = await service.enter(params, consent=form)
    response = _redirect(p.url)
    _set_resume_cookie(request, response, p.code)
    return response


#: set on entry: the codes of the participants who started in this browser (a shared lab
#: computer may hold several); a returning crowdsourcing id gets back in only where it is held
RESUME_COOKIE = "sartrust_resume"
RESUME_COOKIE_DAYS = 30
RESUME_COOKIE_CODES = 8


def _resume_codes(request: Request) -> list[str]:
    return (request.cookies.get(RESUME_COOKIE) or "").split(".")[-RESUME_COOKIE_CODES:]


def _set_resume_cookie(request: Request, response: Response, code: str) -> None:
    codes = [c for c in _resume_codes(request) if c and c != code][1 - RESUME_COOKIE_CODES :]
    response.set_cookie(
        RESUME_COOKIE, ".".join([*codes, code]), max_age=RESUME_COOKIE_DAYS * 86400,
        httponly=True, samesite="lax", path="/",
    )  # fmt: skip


async def _returning(request: Request, service: StudyService, p: ParticipantView) -> Response:
    """A crowdsourcing id seen before: back in with its resume cookie, else a page saying how."""
    if p.code in _resume_codes(request):
        return _redirect(p.url)
    log.warning(
        "participant %s: return by PROLIFIC_PID refused from %s (no resume cookie)",
        p.id,
        client_key(request),
    )
    await service.log_refused_return(p, "return refused: no resume cookie")
    contact = service.protocol.texts.contact
    return _message(
        request,
        "Please continue in the browser you started in",
        "This study was already started with your Prolific ID, in another browser or with "
        "its cookies cleared. To continue, open the study link again in the browser you "
        "started in, or use the personal link shown on your first page. If you have neither, "
        f"please contact {contact}; your progress is kept.",
        status=403,
    )


@router.get("/study/{study_slug}", response_class=HTMLResponse, name="study_entry_of")
async def entry_of(request: Request, study_slug: str, service: ServiceDep) -> Response:
    """The link of one study (the default study's is ``/study``)."""
    return await entry(request, service)


@router.post("/study/{study_slug}", name="study_consent_of")
async def consent_of(
    request: Request, study_slug: str, service: ServiceDep, limiter: LimiterDep
) -> Response:
    return await consent(request, service, limiter)


async def _not_recruiting(request: Request, service: StudyService) -> Response | None:
    """The polite refusal of a new arrival while the study is paused, closed or has its target
    of completers (a returning participant is sent on before this is asked)."""
    record = service.record
    if record is None:
        return None
    reason = None
    if not record.recruiting:
        reason = record.status
    elif record.target_completers is not None:
        counts = await service.manager.read(lambda s: counts_by_status(s, service.study))
        if counts.get("completed", 0) >= record.target_completers:
            reason = "full"
    if reason is None:
        return None
    text = {
        "paused": "This study is not recruiting at the moment. Please try again later, or "
        "return to the page you came from.",
        "closed": "This study has closed and is not recruiting any more. Thank you for your "
        "interest.",
        "full": "This study has all the participants it needs and is not recruiting any more. "
        "Thank you for your interest.",
    }[reason]
    return _message(request, "Not recruiting", text, status=503 if reason == "paused" else 410)


@router.get("/p/{code}", name="study_where")
async def where(request: Request, code: str, service: ServiceDep, limiter: LimiterDep) -> Response:
    if (limited := _page_limit(request, limiter)) is not None:
        return limited
    try:
        p = await service.participant(code)
    except UnknownParticipant as exc:
        return _message(request, "Unknown participant", str(exc), status=404)
    if p.status == "withdrawn":
        return _goodbye(request, service)
    return _redirect(p.url)


def _page_limit(request: Request, limiter: Any) -> Response | None:
    retry = limiter.hit("pages", client_key(request))
    return None if retry is None else too_many(request, limiter, "pages", retry, "page requests")


def _position(text: str) -> int:
    return int(text) if text.isdigit() and len(text) < 6 else -1


@router.get("/p/{code}/{position}/{slug}", name="study_page")
async def show(
    request: Request, code: str, position: str, slug: str, service: ServiceDep,
    limiter: LimiterDep,
) -> Response:  # fmt: skip
    if (limited := _page_limit(request, limiter)) is not None:
        return limited
    try:
        p = await service.participant(code)
    except UnknownParticipant as exc:
        return _message(request, "Unknown participant", str(exc), status=404)
    if p.status == "withdrawn":
        return _goodbye(request, service)
    if not p.flow.is_current(p.state, _position(position), slug):
        return _redirect(p.url)
    if p.page.kind is PageKind.TRIAL or p.flow.practice_playing(p.state):
        return await _trial_page(request, service, p)
    return _page(request, service, p)


async def _trial_page(request: Request, service: StudyService, p: ParticipantView) -> Response:
    async with service.lock(p.code):
        p = await service.participant(p.code)
        if not (p.page.kind is PageKind.TRIAL or p.flow.practice_playing(p.state)):
            return _redirect(p.url)
        if await service.current_trial(p) is None and service.full():
            return _message(
                request,
                "The study is busy",
                "All places for games are taken at the moment. Please reload this page in a "
                "minute; your progress is kept.",
                status=503,
                link=p.url,
            )
        trial = await service.ensure_trial(p)
        if service.trial_closed(trial):
            new = p.flow.trial_finished(p.state, p.state.position)
            reason = f"trial {trial.status}"
            p = await service.save(p, new, reason=reason)
            return _redirect(p.url)
    context = {
        "trial_token": trial.token,
        "ws_url": websocket_url(request, "trial_socket", trial_token=trial.token),
        "next_url": f"/p/{p.code}",
        "study_page": p.page.slug,
        "withdraw_url": f"/p/{p.code}/withdraw",
    }
    return templates.TemplateResponse(request, "play.html", context)


async def _form(request: Request) -> dict[str, str] | None:
    body = await request.body()
    if len(body) > MAX_FORM_BYTES:
        return None
    form = await request.form(max_fields=MAX_FORM_FIELDS)
    return {k: v for k, v in form.items() if isinstance(v, str)}


@router.post("/p/{code}/{position}/{slug}", name="study_submit")
async def submit(
    request: Request, code: str, position: str, slug: str, service: ServiceDep,
    limiter: LimiterDep,
) -> Response:  # fmt: skip
    if (limited := _page_limit(request, limiter)) is not None:
        return limited
    try:
        p = await service.participant(code)
    except UnknownParticipant as exc:
        return _message(request, "Unknown participant", str(exc), status=404)
    if p.status == "withdrawn":
        return _goodbye(request, service)
    form = await _form(request)
    if form is None:
        return _message(request, "Too much data", "The form is too large.", status=413)
    async with service.lock(code):
        p = await service.participant(code)
        if not p.flow.is_current(p.state, _position(position), slug):
            return _message(
                request,
                "That page is over",
                "You cannot go back to or skip ahead to another page of the study; your "
                "answers on that page were not saved. Please continue where you are.",
                status=409,
                link=p.url,
            )
        try:
            sub = p.flow.submit(p.state, p.state.position, form)
        except AnswerError as exc:
            return _page(request, service, p, errors=exc.errors, values=form, status=422)
        except FlowError as exc:
            return _message(request, "Not possible here", str(exc), status=409, link=p.url)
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
            return _message(request, "Already saved", str(exc), status=409, link=p.url)
    return _redirect(p.url)


def _goodbye(request: Request, service: StudyService) -> HTMLResponse:
    return message_page(
        request,
        200,
        "You have withdrawn",
        service.protocol.withdrawal.goodbye,
        actions=[],
        kind="message",
    )


@router.get("/p/{code}/withdraw", response_class=HTMLResponse, name="study_withdraw")
async def withdraw_page(request: Request, code: str, service: ServiceDep) -> Response:
    """The withdraw link of every study page: a confirmation first."""
    try:
        p = await service.participant(code)
    except UnknownParticipant as exc:
        return _message(request, "Unknown participant", str(exc), status=404)
    if p.status == "withdrawn":
        return _goodbye(request, service)
    w = service.protocol.withdrawal
    context = {"code": p.code, "text": w.confirm, "deletes": w.data == "delete"}
    return templates.TemplateResponse(request, "study/withdraw.html", context)


@router.post("/p/{code}/withdraw", name="study_withdraw_confirm")
async def withdraw_confirm(request: Request, code: str, service: ServiceDep) -> Response:
    try:
        p = await service.participant(code)
    except UnknownParticipant as exc:
        return _message(request, "Unknown participant", str(exc), status=404)
    if p.status != "withdrawn":
        delete_data = service.protocol.withdrawal.data == "delete"

        def run() -> list[int]:
            with service.manager.sessions.begin() as s:
                return withdraw(s, p.id, delete_data=delete_data)

        async with service.lock(code):
            trial_ids = await service.manager.writer.run_sync(run)
        for room in list(service.manager.rooms.values()):
            if room.trial_id in trial_ids and room.status in LIVE_STATUSES:
                room.transition(TrialStatus.INVALID, "participant withdrew")
                room.close_all(CLOSE_TRIAL_CLOSED)
    return _goodbye(request, service)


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


__all__ = ["apply_protocol", "install", "router"]
