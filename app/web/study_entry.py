"""The study link: the consent page a visitor sees (nothing stored), the consent that makes them
a participant, a returning crowdsourcing id, and the polite refusal while a study is paused,
closed or full."""

from __future__ import annotations

import logging
import urllib.parse
from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, Response

from app.console.studies import counts_by_status
from app.i18n import N_, Message, translate
from app.study.admission import DeviceReport, judge, parse_report
from app.study.crowdsourcing import outcome_code
from app.study.flow import (
    AnswerError,
    Flow,
    condition_orders,
    entry_params,
)
from app.study.service import NotAdmitted, ParticipantView, StudyService
from app.web.deps import LimiterDep
from app.web.limits import client_key, too_many
from app.web.study_common import (
    ServiceDep,
    error_labels,
    message,
    outcome_context,
    outcome_page,
    page_limit,
    read_form,
    redirect,
)
from app.web.templating import page_language, templates

log = logging.getLogger(__name__)

router = APIRouter(tags=["study"])


def _link_refused(request: Request, exc: AnswerError) -> HTMLResponse:
    language = page_language(request)
    problems = "; ".join(f"{name} {translate(language, why)}" for name, why in exc.errors.items())
    return message(
        request,
        N_("This study link is not valid"),
        Message(
            "The link you opened is incomplete or damaged ({problems}). Please open the study "
            "again from the site that sent you here (for example, from your Prolific "
            "dashboard); if that does not help, contact the researchers.",
            problems=problems,
        ),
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
    device: DeviceReport | None = None,
) -> HTMLResponse:
    """The consent page for a visitor who is not a participant yet (nothing is stored); the
    admission check's `device` report rides along in hidden fields, judged again on consent."""
    protocol = service.protocol
    context: dict[str, Any] = {
        "device": device.fields() if device is not None else {},
        "p": protocol,
        "kind": "consent",
        "position": 0,
        "action": _entry_action(request, params),
        "errors": errors or {},
        "values": {},
        "page_number": 1,
        "page_count": len(Flow(protocol, condition_orders(protocol)[0]).pages),
        "error_labels": error_labels(protocol),
    }
    return templates.TemplateResponse(request, "study/page.html", context, status_code=status)


@router.get("/study", response_class=HTMLResponse, name="study_entry")
async def entry(request: Request, service: ServiceDep, limiter: LimiterDep) -> Response:
    """The study link: the consent page. Only agreeing makes the visitor a participant, so a
    link preview or a curious click stores nothing and holds no counterbalancing row. Every
    view counts toward the address's page limit (a look-up of a returning id reads the
    database)."""
    limited = page_limit(request, limiter)
    if limited is not None:
        return limited
    try:
        params = entry_params(request.query_params.multi_items())
    except AnswerError as exc:
        return _link_refused(request, exc)
    pid = params.get("PROLIFIC_PID")
    if pid is not None and (known := await service.returning(pid)) is not None:
        return await _returning(request, service, known)
    refusal = await _not_recruiting(request, service, params, limiter)
    if refusal is not None:
        return refusal
    # the rules the server checks alone (earlier studies, the browser), then the device check
    screened = await _screen(request, service, params, None, device=False)
    if screened is not None:
        return screened
    if service.protocol.admission.needs_check:
        return _check_page(request, service, params)
    return _visitor_consent(request, service, params)


@router.post("/study", name="study_consent")
async def consent(request: Request, service: ServiceDep, limiter: LimiterDep) -> Response:
    """The visitor's consent: a participant is created, consent stored, in one transaction."""
    limited = page_limit(request, limiter)
    if limited is not None:
        return limited
    try:
        params = entry_params(request.query_params.multi_items())
    except AnswerError as exc:
        return _link_refused(request, exc)
    form = await read_form(request)
    if form is None:
        return message(request, N_("Too much data"), N_("The form is too large."), status=413)
    pid = params.get("PROLIFIC_PID")
    if pid is not None and (known := await service.returning(pid)) is not None:
        # a double click or a second tab: the same participant (in the browser that started)
        return await _returning(request, service, known)
    # before the form is looked at: a paused or closed study shows no consent page again
    refusal = await _not_recruiting(request, service, params, limiter)
    if refusal is not None:
        return refusal
    # every admission rule again, on the device report the form carries (the check page's)
    device = parse_report(form) if service.protocol.admission.needs_check else None
    screened = await _screen(request, service, params, device, device=True)
    if screened is not None:
        return screened
    if form.get("step") == "check":  # the check page's report: admitted, the consent page
        return _visitor_consent(request, service, params, device=device)
    try:
        service.consent(form)
    except AnswerError as exc:
        return _visitor_consent(
            request, service, params, errors=exc.errors, status=422, device=device
        )
    retry = limiter.hit("study_entries", client_key(request))
    if retry is not None:  # per address: one client cannot use up the entries of everyone
        return too_many(request, limiter, "study_entries", retry, N_("new participants"))

    def busy() -> Response:
        return message(
            request,
            N_("Please try again in a minute"),
            N_(
                "Many people are joining right now, so nothing was saved yet. Please wait a "
                "minute, then press “Try again” and agree once more."
            ),
            status=503,
            headers={"Retry-After": "60"},
        )

    if not service.admit():
        return busy()
    try:
        p = await service.enter(params, consent=form, admit=True, device=device)
    except NotAdmitted:  # several workers: the entry rate is counted in the database
        return busy()
    response = redirect(p.url)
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
        return redirect(p.url)
    log.warning(
        "participant %s: return by PROLIFIC_PID refused from %s (no resume cookie)",
        p.id,
        client_key(request),
    )
    await service.log_refused_return(p, "return refused: no resume cookie")
    contact = service.protocol.texts.contact
    return message(
        request,
        N_("Please continue in the browser you started in"),
        Message(
            "This study was already started with your Prolific ID, in another browser or with "
            "its cookies cleared. To continue, open the study link again in the browser you "
            "started in, or use the personal link shown on your first page. If you have "
            "neither, please contact {contact}; your progress is kept.",
            contact=contact,
        ),
        status=403,
    )


@router.get("/study/{study_slug}", response_class=HTMLResponse, name="study_entry_of")
async def entry_of(
    request: Request, study_slug: str, service: ServiceDep, limiter: LimiterDep
) -> Response:
    """The link of one study (the default study's is ``/study``)."""
    return await entry(request, service, limiter)


@router.post("/study/{study_slug}", name="study_consent_of")
async def consent_of(
    request: Request, study_slug: str, service: ServiceDep, limiter: LimiterDep
) -> Response:
    return await consent(request, service, limiter)


def _check_page(request: Request, service: StudyService, params: dict[str, str]) -> Response:
    """The device check before consent: the page measures, then posts its report back."""
    admission = service.protocol.admission
    context: dict[str, Any] = {
        "p": service.protocol,
        "admission": admission,
        "action": _entry_action(request, params),
        "rtt_samples": admission.rtt_samples,
    }
    return templates.TemplateResponse(
        request, "study/admission.html", context, headers={"Cache-Control": "no-store"}
    )


async def _screen(
    request: Request,
    service: StudyService,
    params: dict[str, str],
    report: DeviceReport | None,
    *,
    device: bool,
) -> Response | None:
    """The visitor's refusal by an admission rule (its page, outcome ``screened_out``, counted
    in visitor_outcomes with the rule), the check page when a device report is missing, or
    None: admitted."""
    admission = service.protocol.admission
    earlier = await service.earlier_study(params.get("PROLIFIC_PID"))
    refusal = judge(
        admission,
        user_agent=request.headers.get("user-agent", ""),
        report=report,
        earlier_study=earlier,
        device=device,
    )
    if refusal is None:
        return None
    if refusal.rule == "unchecked":  # a form without the check's report: check first
        return _check_page(request, service, params)
    log.info("visitor screened out (%s) from %s", refusal.reason, client_key(request))
    await service.visitor_outcome("screened_out", refusal.reason)
    protocol = service.protocol
    context: dict[str, Any] = {
        "rule": refusal.rule,
        "details": refusal.details,
        "admission": admission,
        "outcome": outcome_context(
            protocol, "screened_out", outcome_code(protocol, "screened_out", None), params
        ),
    }
    return templates.TemplateResponse(request, "study/screened_out.html", context, status_code=403)


async def _not_recruiting(
    request: Request, service: StudyService, params: dict[str, str], limiter: Any
) -> Response | None:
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
    if reason == "full":
        if (limited := page_limit(request, limiter)) is not None:  # each page is one write
            return limited
        await service.visitor_outcome("study_full", "target of completers reached")
        return outcome_page(
            request,
            service.protocol,
            "study_full",
            code=outcome_code(service.protocol, "study_full", None),
            params=params,
            status=410,
        )
    text = {
        "paused": N_(
            "This study is not recruiting at the moment. Please try again later, or return "
            "to the page you came from."
        ),
        "closed": N_(
            "This study has closed and is not recruiting any more. Thank you for your interest."
        ),
    }[reason]
    return message(request, N_("Not recruiting"), text, status=503 if reason == "paused" else 410)


__all__ = ["RESUME_COOKIE", "router"]
