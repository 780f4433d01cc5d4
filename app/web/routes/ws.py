"""The websocket of a live trial: receive, hand to the room, nothing else (handlers only enqueue)."""

from __future__ import annotations

import asyncio
import contextlib
import logging

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from app.data.models import TrialStatus
from app.i18n import N_, Message
from app.live.manager import Busy, ClosedTrial
from app.live.rooms import messages as p
from app.live.rooms.connection import (
    CLOSE_SERVER_ERROR,
    CLOSE_TOO_MANY,
    CLOSE_TRIAL_CLOSED,
    CLOSE_UNKNOWN,
    Connection,
)
from app.web.deps import LimiterDep, ManagerDep
from app.web.limits import client_key

log = logging.getLogger(__name__)

#: how a closed trial's status reads ("this trial is ended"), as a text the page translates
CLOSED_AS = {"ended": N_("ended"), "invalid": N_("invalid"), "interrupted": N_("interrupted")}

router = APIRouter(tags=["live"])

#: close code of a connection to a trial waiting for its storage (RFC 6455 "try again later")
CLOSE_TRY_AGAIN = 1013


@router.websocket("/ws/trial/{trial_token}", name="trial_socket")
async def trial_socket(
    websocket: WebSocket, trial_token: str, manager: ManagerDep, limiter: LimiterDep
) -> None:
    await websocket.accept()
    address = client_key(websocket)
    for name, key in (("websocket_connects", address), ("trial_connects", trial_token[:64])):
        retry = limiter.hit(name, key)
        if retry is not None:
            limit = limiter.describe_message(name)
            await _too_many(
                websocket,
                Message(
                    "too many connections: {limit} at most; retry in {seconds} s",
                    limit=limit,
                    seconds=retry,
                ),
            )
            return
    found = await manager.host(trial_token)
    if isinstance(found, Busy):  # another worker hosts it and keeps it: the client retries
        with contextlib.suppress(Exception):
            await websocket.send_text(
                p.dump(
                    p.ErrorMessage(code=p.TRIAL_BUSY, message=N_("this trial is busy; retrying"))
                )
            )
            await websocket.close(CLOSE_TRY_AGAIN)
        return
    if found is None or isinstance(found, ClosedTrial):
        await _refuse(websocket, found)
        return
    room = found
    if room.failed:  # stopped by a refused commit: it resumes once the database takes writes
        with contextlib.suppress(Exception):
            await websocket.send_text(
                p.dump(
                    p.ErrorMessage(
                        code=p.SERVER_ERROR,
                        message=N_("the trial cannot be saved right now; reconnect in a moment"),
                    )
                )
            )
            await websocket.close(CLOSE_TRY_AGAIN)
        return
    if room.status in (TrialStatus.INVALID, TrialStatus.INTERRUPTED):
        await _refuse(
            websocket,
            ClosedTrial(
                room.trial_id,
                room.token,
                str(room.status),
                room.committed_tick,
                room.committed_time,
                room.outcome,
            ),
        )
        return
    conn = Connection(websocket, manager.metrics)
    messages = limiter.own_window("messages")
    flood = Message(
        "too many messages (at most {limit}): this one was dropped",
        limit=limiter.describe_message("messages"),
    )
    sender = asyncio.create_task(conn.run_sender())
    try:
        if room.attach(conn):
            while not conn.closed:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    break
                if not messages.hit():
                    conn.send(p.dump(p.ErrorMessage(code=p.RATE_LIMITED, message=flood)))
                    continue
                text = message.get("text")
                if text is None:
                    data = message.get("bytes") or b""
                    text = data.decode("utf-8", errors="replace")
                room.handle_text(conn, text)
    except WebSocketDisconnect:  # the socket broke mid-receive: same as a disconnect
        pass
    except Exception:  # a bug, not a disconnect: say so, and tell the client
        log.exception("trial %s: websocket handler failed", room.trial_id)
        conn.close(CLOSE_SERVER_ERROR)
    finally:
        room.detach(conn)
        with contextlib.suppress(Exception):
            await asyncio.wait_for(sender, timeout=5)


async def _too_many(websocket: WebSocket, message: str) -> None:
    with contextlib.suppress(Exception):
        await websocket.send_text(p.dump(p.ErrorMessage(code=p.RATE_LIMITED, message=message)))
        await websocket.close(CLOSE_TOO_MANY)


async def _refuse(websocket: WebSocket, closed: ClosedTrial | None) -> None:
    with contextlib.suppress(Exception):
        if closed is None:
            await websocket.send_text(
                p.dump(p.ErrorMessage(code=p.UNKNOWN_TRIAL, message=N_("no such trial")))
            )
            await websocket.close(CLOSE_UNKNOWN)
        elif closed.status == str(TrialStatus.ENDED):
            await websocket.send_text(
                p.dump(
                    p.EndedMessage(
                        tick=closed.tick,
                        time=closed.time,
                        status=closed.status,
                        outcome=closed.outcome,
                    )
                )
            )
            await websocket.close(1000)
        else:
            await websocket.send_text(
                p.dump(
                    p.ErrorMessage(
                        code=p.TRIAL_CLOSED,
                        message=Message(
                            "this trial is {status}",
                            status=CLOSED_AS.get(closed.status, closed.status),
                        ),
                    )
                )
            )
            await websocket.close(CLOSE_TRIAL_CLOSED)
