"""Revival of trials stopped by a refused commit (full disk, read-only database, writer process
killed): once the database can be written again, each is rebuilt from what was committed."""

from __future__ import annotations

import asyncio
import logging
from typing import TypeVar

from app.data.models import LIVE_STATUSES, Trial, TrialStatus
from app.live import recovery
from app.live.room import TrialRoom
from app.live.writer import is_transient

T = TypeVar("T")

log = logging.getLogger(__name__)


class Revival:
    """The revival side of :class:`~app.live.manager.LiveManager` (mixed into it)."""

    #: seconds between probes of the database while it cannot be written (doubling up to the max)
    REVIVE_FIRST_WAIT = 0.25
    REVIVE_MAX_WAIT = 4.0

    def _schedule_revival(self, room: TrialRoom) -> None:
        if room.trial_id not in self._revivals and self._loop is not None:
            self._revivals[room.trial_id] = self._loop.create_task(
                self._revive(room), name=f"sartrust-revive-{room.trial_id}"
            )

    async def _revive(self, room: TrialRoom) -> None:
        """Wait until the database can be written, then rebuild ``room``'s trial from what was
        committed (paused: its participant reconnects; nothing acknowledged was lost, as acks
        are sent only after their commit). A trial that cannot be replayed becomes invalid, as
        after a restart; under the restart policy ``replace`` it is replaced."""
        from app.data.db import NotWritable, check_writable

        wait = self.REVIVE_FIRST_WAIT
        try:
            while True:
                await self.clock.sleep(wait)
                try:
                    await self.writer.run_sync(lambda: check_writable(self.engine))
                    break
                except NotWritable:
                    wait = min(2 * wait, self.REVIVE_MAX_WAIT)
            trial = await self.read(lambda s: s.get(Trial, room.trial_id))
            reason = "resumed after a storage failure"
            status = None if trial is None else TrialStatus(trial.status)
            if (
                trial is not None
                and status in LIVE_STATUSES
                and status is not TrialStatus.PENDING
                and self.live.restart_policy != "replace"
            ):
                await self._revive_replayed(room, trial, reason)
                return
            if self.rooms.get(room.token) is room:
                del self.rooms[room.token]
            if trial is None or TrialStatus(trial.status) not in LIVE_STATUSES:
                return  # it was over in the database: the token leads to its record
            if TrialStatus(trial.status) is TrialStatus.PENDING:
                self.make_room(trial)
            elif self.live.restart_policy == "replace":
                new = await self.writer.run_sync(
                    lambda: recovery.interrupt(self, trial, f"{reason} (policy replace)")
                )
                if not self.shared:  # shared: the replacement is hosted where its socket goes
                    self.make_room(new)
                    self.aliases[trial.token] = new.token
        except Exception:
            log.exception("trial %s could not be revived", room.trial_id)
        finally:
            if self._revivals.get(room.trial_id) is asyncio.current_task():
                del self._revivals[room.trial_id]

    async def _revive_replayed(self, room: TrialRoom, trial: Trial, reason: str) -> None:
        """Replay ``trial`` in a reader thread, so the other rooms keep their ticks (the stopped
        room answers "reconnect in a moment" meanwhile), then put the replayed room, paused, in
        its place and log why."""
        loop = asyncio.get_running_loop()
        revived, problem = await loop.run_in_executor(self._readers, recovery.restore, self, trial)
        if self.rooms.get(room.token) is not room:
            return  # something else took the token over meanwhile
        self.rooms[revived.token] = revived
        rows = recovery.settle(revived, TrialStatus(trial.status), problem, reason)
        log.info("trial %s revived at tick %s (%s)", trial.id, revived.game.tick, revived.status)
        try:
            await self.writer.commit(rows)
        except Exception as exc:  # refused again: the next revival starts over
            revived.failed = True
            self._revivals.pop(room.trial_id, None)
            if is_transient(exc):
                self._schedule_revival(revived)
