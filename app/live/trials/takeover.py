"""Shared hosting: several workers on one PostgreSQL database, each trial hosted by the holder
of its lease (:mod:`app.live.hosting.leases`; the tables' queries are
:mod:`app.data.repositories.hosting`). :class:`SharedHosting` is one of the parts
:class:`~app.live.manager.LiveManager` is composed of; it sees of the manager only what
:class:`SharedHostingHost` names."""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from concurrent.futures import Executor, ThreadPoolExecutor
from typing import Any, Protocol, TypeVar

from sqlalchemy import Connection
from sqlalchemy.orm import Session

from app.data.models import LIVE_STATUSES, TrialStatus
from app.data.repositories import hosting as hosting_repo
from app.live.hosting import leases as hosting
from app.live.hosting.leases import HostingSettings
from app.live.refs import CLOSE_SERVICE_RESTART, Busy
from app.live.rooms.clock import Clock
from app.live.rooms.room import TrialRoom
from app.live.storage.writer import Writer
from app.live.trials import recovery

T = TypeVar("T")

log = logging.getLogger(__name__)


class SharedHostingHost(recovery.RecoveryHost, Protocol):
    """What the leases need of the live manager: recovery's needs, its writer, its rooms and
    its clock (a test's own clock decides when this worker thinks its heartbeat is late)."""

    writer: Writer
    hosting: HostingSettings
    clock: Clock
    #: this worker's name in the hosting tables
    worker: str

    def room_of(self, trial_id: int) -> TrialRoom | None: ...

    def forget_room(self, room: TrialRoom) -> None: ...

    def stop_room(self, room: TrialRoom, reason: str, *, notify: bool = True) -> None: ...


class SharedHosting:
    """This worker's heartbeat and trial leases under shared hosting: taking trials over,
    handing them over, fencing itself when its heartbeat fails or comes too late.

    Its own timing (the heartbeat's period, how late a heartbeat is, how long a socket waits
    for a handover) is read from the manager's clock; the leases' expiry is the database's."""

    def __init__(self, host: SharedHostingHost) -> None:
        self.host = host
        # the heartbeat has its own thread and connection (holding the name lock), so a long
        # takeover (replays) never delays it into a false expiry
        self._beat_exec = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sartrust-beat")
        self._lease_exec = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sartrust-lease")
        self._beat_conn: Connection | None = None
        self._beat_task: asyncio.Task[None] | None = None
        self._last_beat = 0.0
        self._fenced = False
        self._taking: dict[int, asyncio.Future[TrialRoom | Busy | None]] = {}

    @property
    def fenced(self) -> bool:
        return self._fenced

    def take(self, trial_id: int) -> asyncio.Future[TrialRoom | Busy | None]:
        """Take ``trial_id`` over (waiting for its host to hand it over if one is alive); one
        attempt at a time per trial, shared by whoever asks meanwhile."""
        pending = self._taking.get(trial_id)
        if pending is None:
            pending = asyncio.ensure_future(self._take_and_wait(trial_id))
            self._taking[trial_id] = pending
            pending.add_done_callback(lambda _: self._taking.pop(trial_id, None))
        return pending

    async def _in(self, executor: Executor, fn: Callable[..., T], *args: Any) -> T:
        return await asyncio.get_running_loop().run_in_executor(executor, fn, *args)

    def _leases(self, work: Callable[[Session], T]) -> T:
        """``work(session)`` in one transaction (blocking: the lease thread)."""
        with self.host.sessions.begin() as s:
            return work(s)

    async def start(self) -> None:
        if self.host.engine.dialect.name != "postgresql":
            raise hosting.HostingError(
                "shared hosting (several workers) needs PostgreSQL; SQLite serves one process"
            )
        started = self.host.clock.now()
        await self._in(self._beat_exec, self._connect_beat)
        self._last_beat = started
        self.host.writer.start()
        # a restarted worker (same name) takes its own trials back at once
        mine = await self._in(self._lease_exec, self._leases,
                              lambda s: hosting_repo.own_leases(s, self.host.worker))  # fmt: skip
        for trial_id in mine:
            await self.adopt(trial_id, reason="server restart")
        self._beat_task = asyncio.get_running_loop().create_task(
            self._beat_loop(), name="sartrust-heartbeat"
        )
        log.info("worker %s hosts trials (shared); %d taken back", self.host.worker, len(mine))

    def _connect_beat(self) -> hosting_repo.Beat:
        if self._beat_conn is not None:
            with contextlib.suppress(Exception):
                self._beat_conn.close()
            self._beat_conn = None
        # autocommit: each renewal commits as it runs, a frozen worker leaves its row unlocked
        conn = self.host.engine.connect().execution_options(isolation_level="AUTOCOMMIT")
        try:
            beat = hosting.register(conn, self.host.worker, self.host.hosting.lease_seconds)
        except BaseException:
            conn.close()
            raise
        self._beat_conn = conn
        return beat

    def _beat(self) -> hosting_repo.Beat:
        lapsed = False
        if self._beat_conn is None or self._beat_conn.closed or self._beat_conn.invalidated:
            lapsed = self._connect_beat().lapsed  # the expiry may have passed while reconnecting
        assert self._beat_conn is not None
        try:
            beat = hosting.heartbeat(
                self._beat_conn, self.host.worker, self.host.hosting.lease_seconds
            )
            return hosting_repo.Beat(beat.requests, beat.lapsed or lapsed)
        except Exception:
            with contextlib.suppress(Exception):
                self._beat_conn.close()
            self._beat_conn = None  # the name lock went with it: take it again next time
            raise

    async def stop_heartbeat(self) -> None:
        if self._beat_task is not None:
            self._beat_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._beat_task

    async def stop(self) -> None:
        """Give every lease up and leave (after :meth:`stop_heartbeat` and the last commit)."""

        def leave() -> None:
            with self.host.sessions.begin() as s:
                hosting_repo.release_all(s, self.host.worker)
            if self._beat_conn is not None:
                with contextlib.suppress(Exception):
                    self._beat_conn.close()
                self._beat_conn = None

        with contextlib.suppress(Exception):  # others then take over at once, not on expiry
            await self._in(self._beat_exec, leave)
        self._beat_exec.shutdown(wait=True)
        self._lease_exec.shutdown(wait=True)

    async def _beat_loop(self) -> None:
        h, clock = self.host.hosting, self.host.clock
        last_sweep = clock.now()
        while True:
            await clock.sleep(h.renew_seconds)
            sent = clock.now()
            try:
                beat = await self._in(self._beat_exec, self._beat)
            except Exception as exc:
                late = clock.now() - self._last_beat
                log.warning("worker %s: heartbeat failed (%s), %.1f s since the last", self.host.worker,
                            exc, late)  # fmt: skip
                if late > h.lease_seconds - h.fence_margin and not self._fenced:
                    self.fence("no heartbeat for too long")
                continue
            if (beat.lapsed or sent - self._last_beat > h.lease_seconds) and not self._fenced:
                # our expiry passed before this renewal (the database says so), or no beat for
                # a whole lease (the process was frozen, say): others may have taken our trials
                # over meanwhile, so stop hosting (the commits' lease check refuses our rows for
                # those trials in any case)
                self.fence("the heartbeat expired" if beat.lapsed else "no heartbeat for a lease")
            self._last_beat = sent
            try:
                if self._fenced:
                    await self._in(
                        self._lease_exec,
                        self._leases,
                        lambda s: hosting_repo.release(
                            s, self.host.worker, hosting_repo.own_leases(s, self.host.worker)
                        ),
                    )
                    self._fenced = False
                for trial_id, request in beat.requests:
                    await self._on_request(trial_id, request)
                if sent - last_sweep >= h.sweep_seconds:
                    last_sweep = sent
                    await self._sweep_orphans()
            except Exception:
                log.exception("worker %s: lease work failed", self.host.worker)

    def fence(self, why: str) -> None:
        """We may have lost our leases: stop hosting before anyone may take them over."""
        log.error("worker %s: %s; dropping its %d rooms", self.host.worker, why,
                  len(self.host.rooms))  # fmt: skip
        self._fenced = True
        for room in list(self.host.rooms.values()):
            self.host.forget_room(room)
            room.close_all(CLOSE_SERVICE_RESTART)

    async def _on_request(self, trial_id: int, request: str) -> None:
        room = self.host.room_of(trial_id)
        if request.startswith(hosting_repo.STOP):
            if room is None:
                found = await self.adopt(trial_id)
                room = found if isinstance(found, TrialRoom) else None
            if room is not None:
                self.host.stop_room(room, request[len(hosting_repo.STOP) :])
            await self._in(self._lease_exec, self._leases,
                           lambda s: hosting_repo.clear_request(s, self.host.worker, trial_id))  # fmt: skip
            return
        # a handover: another worker has this trial's participant on its socket
        if room is not None and room.connections:
            await self._in(self._lease_exec, self._leases,
                           lambda s: hosting_repo.clear_request(s, self.host.worker, trial_id))  # fmt: skip
            return
        if room is not None:
            self.host.forget_room(room)
        await self.host.writer.flush()  # everything of the room is in the log before the next host
        await self._in(self._lease_exec, self._leases,
                       lambda s: hosting_repo.release(s, self.host.worker, [trial_id]))  # fmt: skip
        log.info("worker %s handed trial %s over", self.host.worker, trial_id)

    async def _sweep_orphans(self) -> None:
        h = self.host.hosting
        found = await self._in(
            self._lease_exec,
            self._leases,
            lambda s: hosting_repo.orphans(
                s, pause_limit=self.host.live.pause_limit, grace=h.lease_seconds
            ),
        )
        for trial_id in found:
            if self.host.room_of(trial_id) is not None:
                continue
            room = await self.adopt(trial_id, reason="host lost")
            if isinstance(room, TrialRoom) and room.status is TrialStatus.PENDING:
                room.transition(TrialStatus.INVALID, "never connected within the pause limit")

    async def _take_and_wait(self, trial_id: int) -> TrialRoom | Busy | None:
        clock = self.host.clock
        deadline = clock.now() + self.host.hosting.wait
        while True:
            found = await self.adopt(trial_id, ask=True, reason="host lost")
            if not isinstance(found, hosting_repo.Taken):
                return found
            if found.holder is None:  # closed meanwhile
                return None
            if clock.now() >= deadline:
                return Busy(found.holder)
            await clock.sleep(min(0.25, self.host.hosting.renew_seconds / 4))

    async def adopt(
        self,
        trial_id: int,
        *,
        ask: bool = False,
        stop: str | None = None,
        reason: str = "host lost",
    ) -> TrialRoom | hosting_repo.Taken:
        """Take ``trial_id``'s lease if nobody alive holds it and rebuild its room from the log
        (in the lease thread); the room, or who holds the trial (``Taken``). With ``stop``, a
        trial another worker hosts is asked to stop instead."""

        def work() -> tuple[hosting_repo.Taken, TrialRoom | None, str | None]:
            with self.host.sessions.begin() as s:
                taken = hosting_repo.take(s, trial_id, self.host.worker, ask=ask and stop is None)
                if stop is not None and taken.holder not in (None, self.host.worker):
                    hosting_repo.request_stop(s, trial_id, stop)
            if taken.holder != self.host.worker or taken.trial is None:
                return taken, None, None
            trial = taken.trial
            if trial.status != TrialStatus.PENDING and self.host.live.restart_policy == "replace":
                # as after a restart under this policy: interrupted, a clean replacement, and
                # the lease given up, in one transaction (failing, it is all left to a retry)
                try:
                    recovery.interrupt(
                        self.host,
                        trial,
                        f"{reason} (policy replace)",
                        also=lambda s: hosting_repo.release(s, self.host.worker, [trial_id]),
                    )
                except Exception:
                    with self.host.sessions.begin() as s:
                        hosting_repo.release(s, self.host.worker, [trial_id])
                    raise
                return hosting_repo.Taken(None, None), None, None
            try:
                room, problem = recovery.restore(self.host, taken.trial)
            except Exception:
                with self.host.sessions.begin() as s:
                    hosting_repo.release(s, self.host.worker, [trial_id])
                raise
            return taken, room, problem

        taken, room, problem = await self._in(self._lease_exec, work)
        if room is None:
            return taken
        existing = self.host.rooms.get(room.token)
        if existing is not None:
            return existing
        assert taken.trial is not None
        self.host.rooms[room.token] = room
        ws = recovery.settle(room, TrialStatus(taken.trial.status), problem, reason)
        request = taken.request or ""
        if request.startswith(hosting_repo.STOP) and room.status in LIVE_STATUSES:
            room.transition(TrialStatus.INVALID, request[len(hosting_repo.STOP) :], ws)
        if ws:
            await self.host.writer.commit(ws)
        log.info("worker %s hosts trial %s from tick %s (%s)", self.host.worker, trial_id,
                 room.game.tick, room.status)  # fmt: skip
        return room

    def released(self, room: TrialRoom) -> None:
        """A room left memory: give its lease up."""
        trial_id = room.trial_id

        async def release() -> None:
            await self.host.writer.flush()
            await self._in(self._lease_exec, self._leases,
                           lambda s: hosting_repo.release(s, self.host.worker, [trial_id]))  # fmt: skip

        task = asyncio.get_running_loop().create_task(release())
        task.add_done_callback(lambda t: t.cancelled() or t.exception())
