"""Visitor pages: the start page, the stand-alone demo trial ``/play``, the favicon."""

from __future__ import annotations

import secrets

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, HTMLResponse, RedirectResponse, Response

from app.constants import SEED_MAX
from app.game.settings import GameSettings
from app.game.texts import DEFAULT_WORDING
from app.i18n import N_, Message
from app.i18n.text import localize
from app.web.deps import LimiterDep, ManagerDep
from app.web.errors import HOME, Action, message_page
from app.web.limits import client_key, too_many
from app.web.templating import STATIC_DIR, page_language, templates
from app.web.urls import websocket_url

router = APIRouter(tags=["pages"])

MAX_SEED = SEED_MAX
DEMO_RETRY_SECONDS = 60


@router.get("/", response_class=HTMLResponse)
async def landing(request: Request, manager: ManagerDep) -> HTMLResponse:
    context = {"demo_enabled": manager.live.demo_enabled}
    return templates.TemplateResponse(request, "home.html", context)


@router.get("/favicon.ico", include_in_schema=False)
async def favicon() -> FileResponse:
    return FileResponse(
        STATIC_DIR / "img" / "favicon.ico",
        media_type="image/x-icon",
        headers={"Cache-Control": "public, max-age=86400"},
    )


def parse_seed(text: str | None) -> int | None:
    """A demo seed from the query: a whole number 0..MAX_SEED; None when absent or invalid."""
    if text is None or not text.isascii() or not text.isdigit() or len(text) > 10:
        return None
    value = int(text)
    return value if value <= MAX_SEED else None


def _all_taken(n: int) -> str:
    if n == 1:
        return N_("1 demo game is running already. Please try again in a minute.")
    return Message("{n} demo games are running already. Please try again in a minute.", n=n)


@router.get("/play")
async def play_new(
    request: Request, manager: ManagerDep, limiter: LimiterDep, seed: str | None = None
) -> Response:
    """Start a stand-alone demo trial, then redirect to its page (a refresh keeps the trial)."""
    if not manager.live.demo_enabled:
        return message_page(
            request, 404, N_("Demo games are switched off"),
            N_("This server runs a study only. If you are taking part, please use the link the "
               "study gave you."),
        )  # fmt: skip
    chosen = parse_seed(seed) if seed not in (None, "") else secrets.randbelow(SEED_MAX)
    if chosen is None:
        return message_page(
            request, 422, N_("This game number cannot be used"),
            Message("“seed” must be a whole number from 0 to {max} (you gave “{seed}”). "
                    "Leave it out to get a random game.", max=f"{MAX_SEED:,}", seed=seed),
            actions=[Action(N_("Play a random demo game"), "/play", primary=True), HOME],
        )  # fmt: skip
    retry = limiter.hit("demo_trials", client_key(request))
    if retry is not None:
        return too_many(request, limiter, "demo_trials", retry, N_("new demo games"))
    # the SPEC's game, the robots speaking the language of the server's pages
    words = localize(DEFAULT_WORDING, page_language(request))
    room = await manager.trials.create_demo_trial(seed=chosen, settings=GameSettings(wording=words))
    if room is None:
        return message_page(
            request, 429, N_("All demo games are taken"),
            _all_taken(manager.live.demo_max_trials),
            headers={"Retry-After": str(DEMO_RETRY_SECONDS)},
        )  # fmt: skip
    return RedirectResponse(f"/play/{room.token}", status_code=303)


@router.get("/play/{trial_token}", response_class=HTMLResponse, name="play_page")
async def play_page(request: Request, trial_token: str, manager: ManagerDep) -> Response:
    found = await manager.resolve(trial_token)
    if found is None:
        return message_page(
            request, 404, N_("This game does not exist"),
            N_("This link does not lead to a game: it may be mistyped, or the game ended long "
               "ago and was cleared."),
            actions=[Action(N_("Play a new demo game"), "/play", primary=True), HOME]
            if manager.live.demo_enabled else [HOME],
        )  # fmt: skip
    ws_url = websocket_url(request, "trial_socket", trial_token=trial_token)
    context = {"trial_token": trial_token, "ws_url": ws_url}
    return templates.TemplateResponse(request, "play.html", context)
