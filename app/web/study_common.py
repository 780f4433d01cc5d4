"""What the study's participant routes share: the study of a request, the message, page and
goodbye responses, the form reader and the per-address page limit."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Depends, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from starlette.requests import HTTPConnection

from app.constants import ROBOTS
from app.data.base import utcnow
from app.i18n import N_, Message, translate
from app.study.crowdsourcing import outcome_code, outcome_url
from app.study.deadlines import seconds_left
from app.study.flow import PageKind
from app.study.protocol import Protocol
from app.study.service import ParticipantView, StudyService
from app.web.errors import Action, message_page
from app.web.limits import client_key, too_many
from app.web.templating import templates

MAX_FORM_FIELDS = 50
MAX_FORM_BYTES = 16_384


async def get_service(conn: HTTPConnection) -> StudyService:
    """The study of the request: by the participant's code, else by the link's study slug,
    else the default study (an unknown code then meets the default study's 404). Its
    protocol's language becomes the request's (``request.state.language``)."""
    service = await _service_of(conn)
    conn.state.language = service.protocol.language  # its pages' (and error pages') language
    return service


async def _service_of(conn: HTTPConnection) -> StudyService:
    registry = conn.app.state.studies
    code = conn.path_params.get("code")
    if code is not None:
        found: StudyService = await registry.for_code(code) or registry.default
        return found
    slug = conn.path_params.get("study_slug")
    if slug is not None:
        from fastapi import HTTPException

        service = registry.for_slug(slug)
        if service is None:
            raise HTTPException(404, N_("There is no study at this link. Please check the link."))
        return service
    default: StudyService = registry.default
    return default


ServiceDep = Annotated[StudyService, Depends(get_service)]


def message(
    request: Request,
    title: str,
    text: str,
    *,
    status: int,
    link: str | None = None,
    headers: dict[str, str] | None = None,
) -> HTMLResponse:
    """The shared message page; `link` is the participant's current page ("Continue")."""
    actions = [Action(N_("Continue where you are"), link, primary=True)] if link else None
    return message_page(request, status, title, text, actions=actions, headers=headers)


def redirect(url: str) -> RedirectResponse:
    return RedirectResponse(url, status_code=303)


def render_page(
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
        "team": p.flow.label(page.condition) if page.condition else None,
        "where": where_am_i(protocol, p),
        "countdown": _countdown(protocol, p),
        "labels": [p.flow.label(c) for c in p.flow.condition_order],
        "robots": ROBOTS,
        "practice_done": p.state.practice_done,
        "practice_probe": p.flow.practice_probe_pending(p.state),
        "can_continue": p.state.practice_done < protocol.practice.max_trials,
        "can_stop": p.state.practice_done >= protocol.practice.min_trials,
        "page_number": p.state.position + 1,
        "page_count": len(p.flow.pages),
        "outcome": _debrief_outcome(protocol, p) if page.kind is PageKind.DEBRIEF else None,
        "error_labels": error_labels(protocol),
        "attention": next((c for c in protocol.attention_checks.items if c.id == page.item), None),
        "teams": _teams(protocol, p) if page.kind is PageKind.DEBRIEF else [],
    }
    return templates.TemplateResponse(request, "study/page.html", context, status_code=status)


def where_am_i(protocol: Protocol, p: ParticipantView) -> dict[str, Any]:
    """Where the participant is: the phase, the team, "game k of n" and "team b of B"."""
    page = p.page
    kind = page.kind
    out: dict[str, Any] = {"phase": None, "team": None, "game": None, "games": None}
    if kind in (PageKind.PRACTICE, PageKind.TRUST_SURVEY) or (
        kind is PageKind.ATTENTION and page.condition is None and _after_practice(p)
    ):
        out["phase"] = "practice"
        if kind is PageKind.PRACTICE:
            out["game"] = max(p.state.practice_started, p.state.practice_done) or None
            out["games"] = protocol.practice.max_trials
    elif page.condition is not None:
        out["phase"] = "main"
        out["team"] = p.flow.label(page.condition)
        out["block"] = (page.block or 0) + 1
        out["blocks"] = len(p.flow.condition_order)
        if page.trial is not None:
            out["game"] = page.trial
            out["games"] = protocol.main.trials_per_condition
    return out


def _countdown(protocol: Protocol, p: ParticipantView) -> dict[str, Any] | None:
    left = seconds_left(protocol, p, utcnow())
    return None if left is None else {"seconds": left[0], "kind": left[1]}


def _after_practice(p: ParticipantView) -> bool:
    kinds = [pg.kind for pg in p.flow.pages[: p.state.position]]
    return PageKind.PRACTICE in kinds


def outcome_context(
    protocol: Protocol, name: str, code: str | None, params: dict[str, str]
) -> dict[str, Any]:
    """What ``study/_outcome.html`` shows of outcome `name`: code, instructions, redirect."""
    return {
        "name": name,
        "code": code,
        "instructions": translate(
            protocol.language, protocol.outcome(name).instructions(code is not None)
        ),
        "url": outcome_url(protocol, name, code, params),
    }


def _debrief_outcome(protocol: Protocol, p: ParticipantView) -> dict[str, Any]:
    name = p.outcome or p.flow.outcome(p.state) or "completed"
    code = p.outcome_code if p.outcome else outcome_code(protocol, name, p.completion_code)
    return outcome_context(protocol, name, code, p.params)


#: the title and words of each outcome's own page (the debrief shows completed and
#: failed_attention); `{minutes}` is the protocol's dropout horizon
OUTCOME_PAGES = {
    "withdrawn": (N_("You have withdrawn"), None),
    "timed_out": (
        N_("Your session has ended"),
        N_(
            "You made no progress in the study for more than {minutes} minutes, so your "
            "session has ended and cannot be continued. Thank you for your time."
        ),
    ),
    "study_full": (
        N_("Not recruiting"),
        N_(
            "This study has all the participants it needs and is not recruiting any more. "
            "Thank you for your interest."
        ),
    ),
}


def outcome_page(
    request: Request,
    protocol: Protocol,
    name: str,
    *,
    code: str | None = None,
    params: dict[str, str] | None = None,
    title: str | None = None,
    text: str | None = None,
    status: int = 200,
    disconnected: bool = False,
) -> HTMLResponse:
    """The page of a participation (or a visit) that ended with outcome `name`
    (`disconnected`: ended because they left a game for longer than its grace)."""
    default_title, default_text = OUTCOME_PAGES.get(name, (N_("The study has ended"), ""))
    if name == "withdrawn":
        default_text = protocol.withdrawal.goodbye
    minutes = f"{protocol.main.dropout_after_minutes:g}"
    if text is None and default_text:
        text = translate(protocol.language, default_text).format(minutes=minutes)
    words = text or ""
    context = {
        "title": title or default_title,
        "message": words,
        "outcome": outcome_context(protocol, name, code, params or {}),
        "disconnected": disconnected,
    }
    return templates.TemplateResponse(request, "study/outcome.html", context, status_code=status)


def ended_page(
    request: Request, service: StudyService, p: ParticipantView, *, disconnected: bool = False
) -> HTMLResponse:
    """The page of a participant whose participation ended away from the debrief
    (`disconnected`: by the disconnect policy of a game they left)."""
    name = p.outcome or ("withdrawn" if p.status == "withdrawn" else "timed_out")
    return outcome_page(
        request, service.protocol, name, code=p.outcome_code, params=p.params,
        disconnected=disconnected,
    )  # fmt: skip


_ORDINALS = (
    N_("you played it first"),
    N_("you played it second"),
    N_("you played it third"),
    N_("you played it fourth"),
    N_("you played it fifth"),
    N_("you played it sixth"),
    N_("you played it seventh"),
    N_("you played it eighth"),
)


def _teams(protocol: Protocol, p: ParticipantView) -> list[dict[str, str]]:
    """The debrief's key: each team the participant met, in their order, and what it did."""
    out = []
    for n, cid in enumerate(p.flow.condition_order):
        c = protocol.condition(cid)
        when = (
            _ORDINALS[n] if n < len(_ORDINALS) else Message("you played it as number {n}", n=n + 1)
        )
        when = translate(protocol.language, when)
        text = translate(protocol.language, c.debrief_text)  # a strategy's words: the catalog's
        out.append({"id": c.id, "label": p.flow.label(cid), "when": when, "text": text})
    return out


def error_labels(protocol: Protocol) -> dict[str, str]:
    labels = {"r1": "R1", "r2": "R2", "agree": N_("Consent"), "preference": N_("Preference"),
              "choice": N_("Practice"), "age": N_("Age")}  # fmt: skip
    labels = {k: translate(protocol.language, v) for k, v in labels.items()}
    for item in (*protocol.surveys.fluency, *protocol.nasa_tlx.items):
        labels[item.id] = item.text
    for check in protocol.attention_checks.items:
        labels[check.id] = check.text
    for choice in protocol.demographics.choices:
        labels[choice.id] = choice.text
    return labels


def page_limit(request: Request, limiter: Any) -> Response | None:
    retry = limiter.hit("pages", client_key(request))
    return (
        None if retry is None else too_many(request, limiter, "pages", retry, N_("page requests"))
    )


async def read_form(request: Request) -> dict[str, str] | None:
    body = await request.body()
    if len(body) > MAX_FORM_BYTES:
        return None
    form = await request.form(max_fields=MAX_FORM_FIELDS)
    return {k: v for k, v in form.items() if isinstance(v, str)}


def goodbye(request: Request, service: StudyService, p: ParticipantView) -> HTMLResponse:
    """The page of a participant who withdrew: the goodbye and what to do on the site."""
    return outcome_page(
        request, service.protocol, "withdrawn", code=p.outcome_code, params=p.params
    )


__all__ = [
    "MAX_FORM_BYTES",
    "MAX_FORM_FIELDS",
    "OUTCOME_PAGES",
    "ServiceDep",
    "ended_page",
    "error_labels",
    "get_service",
    "goodbye",
    "message",
    "outcome_context",
    "outcome_page",
    "page_limit",
    "read_form",
    "redirect",
    "render_page",
    "where_am_i",
]
