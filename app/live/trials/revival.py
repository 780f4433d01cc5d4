"""Revival of trials stopped by a refused commit (full disk, read-only database, writer process
killed): once the database can be written again, each is rebuilt from what was committed."""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from concurrent.futures import Executor
from typing import Protocol, TypeVar

from sqlalchemy.orm import Session

from app.data.models import LIVE_STATUSES, Trial, TrialStatus
from app.data.repositories import trials as trials_repo
from app.live.rooms.clock import Clock
from app.live.rooms.room import TrialRoom
from app.live.storage.writer import Writer, is_transient
from app.live.trials import recovery

T = TypeVar("T")

log = logging.getLogger(__name__)


class RevivalHost(recovery.RecoveryHost, Protocol):
    """What revival needs of the live manager: recovery's needs, its clock, writer and reads."""

    clock: Clock
    writer: Writer
    shared: bool

    async def read(self, query: Callable[[Session], T]) -> T: ...


class Revival:
    """The trials being revived, each by a task of its own (one of the parts
    :class:`~app.live.manager.LiveManager` is composed of)."""

    #: seconds between probes of the database while it cannot be written (doubling up to the max)
    REVIVE_FIRST_WAIT = 0.25
    REVIVE_MAX_WAIT = 4.0

    def __init__(self, host: RevivalHost, readers: Executor) -> None:
        self.host = host
        self._readers = readers  # the replays run here, off the event loop
        self._tasks: dict[int, asyncio.Task[None]] = {}  # trial id -> its revival

    def __contains__(self, trial_id: int) -> bool:
        """Whether ``trial_id`` is being revived."""
        return trial_id in self._tasks

    def schedule(self, room: TrialRoom) -> None:
        """Revive ``room``'s trial once the database can be written (once per trial)."""
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:  # not on the event loop: the server has not started
            return
        if room.trial_id not in self._tasks:
            self._tasks[room.trial_id] = loop.create_task(
                self._revive(room), name=f"sartrust-revive-{room.trial_id}"
            )

    async def stop(self) -> None:
        """Cancel every revival under way."""
        for task in list(self._tasks.values()):
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    async def _revive(self, room: TrialRoom) -> None:
        """Wait until the database can be written, then rebuild ``room``'s trial from what was
        committed (paused: its participant reconnects; nothing acknowledged was lost, as acks
        are sent only after their commit). A trial that cannot be replayed becomes invalid, as
        after a restart; under the restart policy ``replace`` it is replaced."""
        from app.data.db import NotWritable, check_writable

        host = self.host

        wait = self.REVIVE_FIRST_WAIT
        try:
            while True:
                await host.clock.sleep(wait)
                try:
                    await host.writer.run_sync(lambda: check_writable(host.engine))
                    break
                except NotWritable:
                    wait = min(2 * wait, self.REVIVE_MAX_WAIT)
            trial = await host.read(lambda s: trials_repo.trial(s, room.trial_id))
            reason = "resumed after a storage failure"
            status = None if trial is None else TrialStatus(trial.status)
            if (
                trial is not None
                and status in LIVE_STATUSES
                and status is not TrialStatus.PENDING
                and host.live.restart_policy != "replace"
            ):
                await self._revive_replayed(room, trial, reason)
                return
            if host.rooms.get(room.token) is room:
                del host.rooms[room.token]
            if trial is None or TrialStatus(trial.status) not in LIVE_STATUSES:
                return  # it was over in the database: the token leads to its record
            if TrialStatus(trial.status) is TrialStatus.PENDING:
                host.make_room(trial)
            elif host.live.restart_policy == "replace":
                new = await host.writer.run_sync(
                    lambda: recovery.interrupt(host, trial, f"{reason} (policy replace)")
                )
                if not host.shared:  # shared: the replacement is hosted where its socket goes
                    host.make_room(new)
                    host.aliases[trial.token] = new.token
        except Exception:
            log.exception("trial %s could not be revived", room.trial_id)
        finally:
            if self._tasks.get(room.trial_id) is asyncio.current_task():
                del self._tasks[room.trial_id]

    async def _revive_replayed(self, room: TrialRoom, trial: Trial, reason: str) -> None:
        """Replay ``trial`` in a reader thread, so the other rooms keep their ticks (the stopped
        room answers "reconnect in a moment" meanwhile), then put the replayed room, paused, in
        its place and log why."""
        host = self.host
        loop = asyncio.get_running_loop()
        revived, problem = await loop.run_in_executor(self._readers, recovery.restore, host, trial)
        if host.rooms.get(room.token) is not room:
            return  # something else took the token over meanwhile
        host.rooms[revived.token] = revived
        rows = recovery.settle(revived, TrialStatus(trial.status), problem, reason)
        log.info("trial %s revived at tick %s (%s)", trial.id, revived.game.tick, revived.status)
        try:
            await host.writer.commit(rows)
        except Exception as exc:  # refused again: the next revival starts over
            revived.failed = True
            self._tasks.pop(room.trial_id, None)
            if is_transient(exc):
                self.schedule(revived)
