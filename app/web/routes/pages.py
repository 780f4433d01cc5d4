"""Participant-facing pages: the landing page and the stand-alone demo trial ``/play``."""

from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from jinja2 import TemplateNotFound

from app.web.deps import ManagerDep
from app.web.templating import templates

router = APIRouter(tags=["pages"])

MAX_SEED = 2**31 - 1


def _page(title: str, body: str, status_code: int = 200) -> HTMLResponse:
    html = (
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>{title}</title></head><body style='font-family:sans-serif;max-width:40em;"
        f"margin:3em auto'><h1>{title}</h1>{body}</body></html>"
    )
    return HTMLResponse(html, status_code=status_code)


@router.get("/", response_class=HTMLResponse)
async def landing() -> HTMLResponse:
    return _page(
        "SARTrust",
        "<p>A search-and-rescue game with two robots, for human–robot trust studies.</p>"
        "<p><a href='/study'>Take part in the study</a> (participants: use the link you were "
        "given, it may carry your recruitment ids)</p>"
        "<p><a href='/play'>Play a demo trial</a> (outside any study; nothing is counted)</p>",
    )


@router.get("/play")
async def play_new(
    manager: ManagerDep,
    seed: Annotated[int | None, Query(ge=0, le=MAX_SEED)] = None,
) -> Response:
    """Start a stand-alone demo trial, then redirect to its page (a refresh keeps the trial)."""
    if not manager.live.demo_enabled:
        return _page("Demo trials are switched off", "<p>Please use your study link.</p>", 404)
    room = await manager.create_demo_trial(
        seed=seed if seed is not None else secrets.randbelow(MAX_SEED)
    )
    if room is None:
        return _page(
            "Too many demo trials",
            f"<p>{manager.live.demo_max_trials} demo trials are running already. "
            "Please try again in a few minutes.</p>",
            429,
        )
    return RedirectResponse(f"/play/{room.token}", status_code=303)


@router.get("/play/{trial_token}", response_class=HTMLResponse, name="play_page")
async def play_page(request: Request, trial_token: str, manager: ManagerDep) -> Response:
    found = await manager.resolve(trial_token)
    if found is None:
        return _page("Unknown trial", "<p>This link does not lead to a trial.</p>", 404)
    scheme = "wss" if request.url.scheme == "https" else "ws"
    ws_url = f"{scheme}://{request.url.netloc}/ws/trial/{trial_token}"
    context = {"trial_token": trial_token, "ws_url": ws_url}
    try:
        return templates.TemplateResponse(request, "play.html", context)
    except TemplateNotFound:
        return _page(
            "SARTrust trial",
            f"<p>Trial <code>{trial_token}</code>; websocket <code>{ws_url}</code>.</p>"
            "<p>(The play page template is not installed.)</p>",
        )
