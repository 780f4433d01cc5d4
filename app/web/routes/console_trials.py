"""One trial on the console: its page, its whole record as JSON (hidden state included), the
live view's pushed updates, and ending a stuck trial."""

from __future__ import annotations

import asyncio
import gzip
import time
from collections.abc import AsyncIterator
from functools import partial
from typing import Annotated, Any

from fastapi import Form, HTTPException, Query, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response, StreamingResponse
from sqlalchemy.orm import Session

from app.console import replay as replays
from app.console import roles
from app.console import studies as records
from app.console import trial_details as details
from app.console.accounts import LoginSession
from app.data.repositories import trials as trials_repo
from app.web.auth import ExperimenterDep
from app.web.routes.console_base import (
    MAX_REASON,
    console_router,
    end_live_trial,
    event_stream,
    read,
    reason_of,
    render,
    require,
    write,
)

router = console_router()

TRIAL_PERIOD = 0.5  # s between trial-view updates
TRIAL_REREAD = 5.0  # s: a trial view reads its rows at least this often


async def _trial(
    request: Request, token: str, login: LoginSession, ability: str = roles.WATCH
) -> dict[str, Any]:
    """The trial's record, if ``login`` may ``ability`` in its study (a trial of no study: an
    admin only)."""
    found = await _record(request, token)
    await require(request, login, found["study"], ability)
    return found


async def _record(request: Request, token: str) -> dict[str, Any]:
    if not 8 <= len(token) <= 64:
        raise HTTPException(404, "no such trial")

    def query(s: Session) -> dict[str, Any] | None:
        trial = trials_repo.trial_by_token(s, token)
        if trial is None:
            return None
        return details.trial_details(s, trials_repo.latest_trial(s, trial))

    found = await read(request, query)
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
async def trial_page(request: Request, token: str, login: ExperimenterDep) -> HTMLResponse:
    trial = await _trial(request, token, login)
    return render(request, "console/trial.html", {"trial": trial})


async def _trial_log(request: Request, token: str) -> replays.TrialLog:
    if not 8 <= len(token) <= 64:
        raise HTTPException(404, "no such trial")

    def query(s: Session) -> replays.TrialLog | None:
        trial = trials_repo.trial_by_token(s, token)
        if trial is None:
            return None
        return replays.load_log(s, trials_repo.latest_trial(s, trial))

    found = await read(request, query)
    if found is None:
        raise HTTPException(404, "no such trial")
    return found


@router.get("/trials/{token}/replay", response_class=HTMLResponse, name="console_trial_replay")
async def replay_page(request: Request, token: str, login: ExperimenterDep) -> HTMLResponse:
    """The replay viewer; its data comes from ``/console/api/trials/{token}/replay``."""
    trial = await _trial(request, token, login)
    request.app.state.live.warm_compute()  # the replay runs there: start it while the page loads
    return render(request, "console/replay.html", {"trial": trial})


@router.get("/api/trials/{token}/replay", name="console_trial_replay_data")
async def replay_json(
    request: Request,
    token: str,
    login: ExperimenterDep,
    start: Annotated[int, Query(alias="from", ge=0, description="first tick of the frames")] = 0,
    stop: Annotated[int | None, Query(alias="to", ge=0, description="last tick replayed")] = None,
) -> Response:
    """The trial replayed from its seed and logged inputs, every tick checked against the log:
    the frames of ticks ``from`` to ``to`` (from tick 0: the full state, then patches tick by
    tick), each tick's state digest, the first tick where the replay differs from the log (if
    any), messages, windows and autonomy."""
    log = await _trial_log(request, token)
    await require(request, login, log.info["study"], roles.WATCH)
    body: bytes = await request.app.state.live.compute(replays.replay_gzip, log, start, stop)
    headers = {"Cache-Control": "no-store", "Vary": "Accept-Encoding"}
    if "gzip" in request.headers.get("accept-encoding", ""):
        headers["Content-Encoding"] = "gzip"
    else:
        body = gzip.decompress(body)
    return Response(body, media_type="application/json", headers=headers)


@router.get("/api/trials/{token}", name="console_trial_details")
async def trial_json(request: Request, token: str, login: ExperimenterDep) -> dict[str, Any]:
    """The whole trial, hidden state included: condition, autonomy, trust windows, messages."""
    trial = await _trial(request, token, login)
    trial["live"] = _live_state(request, trial["token"])
    return trial


def _trial_rows(s: Session, token: str, after_window: int, after_message: int) -> dict[str, Any]:
    t = trials_repo.trial_by_token(s, token)
    assert t is not None
    return {
        "status": t.status,
        "time": t.time,
        "windows": details.window_rows(s, t.id, after_id=after_window),
        "messages": details.message_rows(s, t.id, after_id=after_message),
        "autonomy": details.autonomy_rows(s, t.id),
        "outcome": details.outcome_summary(trials_repo.outcome_of(s, t.id)),
    }


async def _trial_updates(request: Request, trial: dict[str, Any]) -> AsyncIterator[dict[str, Any]]:
    """The live state every half second; new windows and messages as they are committed.

    The database is read again only when the live room says rows the view shows were
    committed since the last read (``room.rows_version``), or when there is no live room,
    and at least every ``TRIAL_REREAD`` seconds; otherwise an update carries the live state
    with the last rows' status, outcome and autonomy (no new windows or messages).
    """
    manager = request.app.state.live
    token = trial["token"]
    room = manager.room(token)
    version = room.rows_version if room is not None else None
    yield {**trial, "live": _live_state(request, token), "full": True}
    last_window = max((w["id"] for w in trial["windows"]), default=0)
    last_message = max((m["id"] for m in trial["messages"]), default=0)
    last: dict[str, Any] = {k: trial[k] for k in ("status", "time", "autonomy", "outcome")}
    read_at = time.monotonic()
    while True:
        await asyncio.sleep(TRIAL_PERIOD)
        room = manager.room(token)
        now_version = room.rows_version if room is not None else None
        if (
            now_version is None
            or now_version != version
            or time.monotonic() - read_at > TRIAL_REREAD
        ):
            version, read_at = now_version, time.monotonic()
            query = partial(
                _trial_rows, token=token, after_window=last_window, after_message=last_message
            )
            update = await read(request, query)
            last_window = max((w["id"] for w in update["windows"]), default=last_window)
            last_message = max((m["id"] for m in update["messages"]), default=last_message)
            last = {k: update[k] for k in ("status", "time", "autonomy", "outcome")}
        else:
            update = {**last, "windows": [], "messages": []}
        yield {**update, "live": _live_state(request, token)}


@router.get("/api/trials/{token}/events", name="console_trial_events")
async def trial_events(request: Request, token: str, login: ExperimenterDep) -> StreamingResponse:
    trial = await _trial(request, token, login)  # 404 or 403 before the stream starts
    return event_stream(request, _trial_updates(request, trial))


@router.post("/trials/{token}/end", name="console_end_trial")
async def end_trial(
    request: Request,
    token: str,
    login: ExperimenterDep,
    reason: Annotated[str, Form(max_length=MAX_REASON * 2)] = "",
) -> Response:
    """End a stuck trial: marked invalid with the reason; the participant moves on."""
    trial = await _trial(request, token, login, roles.ACT)
    why = reason_of(reason)
    if not await end_live_trial(
        request, trial["token"], f"ended by experimenter {login.email}: {why}"
    ):
        raise HTTPException(409, f"this trial is {trial['status']}, not running")

    def run() -> None:
        with request.app.state.live.sessions.begin() as s:
            records.log_action(
                s, who=login.email, action="trial ended", target_kind="trial",
                target=trial["token"], study=trial["study"], reason=why,
                data={"participant": trial["participant"], "status": trial["status"]},
            )  # fmt: skip

    await write(request, run)
    return RedirectResponse(f"/console/trials/{trial['token']}", status_code=303)


__all__ = ["router"]
