"""The live server's trial rooms stepped as fast as the CPU allows: no clock, no sockets.

`HeadlessManager` is the server's `LiveManager` (the same rooms, controllers, write sets and
writer) without tick clocks: a room that starts running joins no clock, and `play_trial` steps
it itself, tick after tick, handing each view to a player and its inputs to the room exactly as
a websocket message would (`TrialRoom.handle_text`). So what is stored is what the server would
have stored for the same inputs at the same ticks. Rows are committed in batches of
`FLUSH_ROWS` and at the trial's end (with the latent trust of a synthetic player).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import orjson

from app.data.models import TrialStatus
from app.data.synthetic_models import LatentTrustRow
from app.live.manager import LiveManager
from app.live.rooms.room import TrialRoom
from app.live.storage.writer import WriteSet

FLUSH_ROWS = 20_000

#: a player: the inputs (dicts of the websocket protocol) to send after a view
Player = Callable[[dict[str, Any]], list[dict[str, Any]]]


class HeadlessManager(LiveManager):
    """A `LiveManager` whose rooms are stepped by `play_trial`, not by tick clocks."""

    async def start(self) -> None:
        import asyncio

        self._loop = asyncio.get_running_loop()
        self.writer.start()

    async def stop(self) -> None:
        await self.writer.flush()
        await self.writer.stop()
        self._readers.shutdown(wait=True)
        if self._fitter is not None:
            self._fitter.shutdown(wait=True)
            self._fitter = None

    def on_room_status(self, room: TrialRoom, old: TrialStatus, new: TrialStatus) -> None:
        pass  # no clocks: play_trial steps the room


class _Connection:
    """Stands in for a participant's websocket: collects what the room answers."""

    def __init__(self) -> None:
        self.errors: list[str] = []

    def send(self, text: str, tick_start: float | None = None) -> None:
        if '"type":"error"' in text:
            self.errors.append(text)

    def close(self, code: int = 1000) -> None:
        pass


class HeadlessError(RuntimeError):
    """The room refused an input a player sent (a bug in the player or the room)."""


async def play_trial(
    manager: HeadlessManager,
    token: str,
    player: Player,
    *,
    latent: Callable[[], list[dict[str, Any]]] | None = None,
    latent_data: dict[str, Any] | None = None,
) -> dict[str, Any] | None:
    """Play trial `token` to its end; returns its outcome. `latent()` gives latent-trust rows."""
    room = manager.room(token)
    if room is None:
        raise HeadlessError(f"no room for trial {token}")
    if room.status in (TrialStatus.PENDING, TrialStatus.PAUSED):
        room.transition(TrialStatus.RUNNING, "connected")  # as a connecting participant does
    conn = _Connection()
    batch = WriteSet()
    seq = room.last_seq
    while room.status is TrialStatus.RUNNING and not room.failed:
        for payload in player(room.view):
            seq += 1
            room.handle_text(
                conn, orjson.dumps({"v": 1, "type": "input", "seq": seq, "input": payload}).decode()
            )
        if conn.errors:
            raise HeadlessError(f"trial {token}: {conn.errors[0]}")
        room.step(batch, manager.loop_time())
        if batch.n_rows >= FLUSH_ROWS:
            manager.writer.submit(batch)
            batch = WriteSet()
    player(room.view)  # the outcome's view: a synthetic player reacts to the result
    if latent is not None:
        for row in latent():
            batch.insert(
                LatentTrustRow, {"trial_id": room.trial_id, "data": latent_data or {}, **row}
            )
    manager.writer.submit(batch)
    await manager.writer.flush()
    if room.failed:
        raise HeadlessError(f"trial {token}: its rows could not be committed")
    manager.rooms.pop(room.token, None)
    return room.outcome


__all__ = ["FLUSH_ROWS", "HeadlessError", "HeadlessManager", "Player", "play_trial"]
