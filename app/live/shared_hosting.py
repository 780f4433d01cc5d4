"""Shared hosting: several workers on one PostgreSQL database, each trial hosted by the holder
of its lease (:mod:`app.live.hosting` has the tables' queries)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from concurrent.futures import Executor
from typing import Any, TypeVar

from sqlalchemy.orm import Session

from app.data.models import LIVE_STATUSES, TrialStatus
from app.data.repositories import trials as trials_repo
from app.live import hosting, recovery
from app.live import protocol as p
from app.live.connection import CLOSE_TRIAL_CLOSED
from app.live.refs import CLOSE_SERVICE_RESTART, Busy
from app.live.room import TrialRoom

T = TypeVar("T")

log = logging.getLogger(__name__)


class SharedHosting:
    """The lease side of :class:`~app.live.manager.LiveManager` (mixed into it)."""

    async def _in(self, executor: Executor, fn: Callable[..., T], *args: Any) -> T:
        return await asyncio.get_running_loop().run_in_executor(executor, fn, *args)

    def _leases(self, work: Callable[[Session], T]) -> T:
        """``work(session)`` in one transaction (blocking: the lease thread)."""
        with self.sessions.begin() as s:
            return work(s)

    async def _start_shared(self) -> None:
        if self.engine.dialect.name != "postgresql":
            raise hosting.HostingError(
                "shared hosting (several workers) needs PostgreSQL; SQLite serves one process"
            )
        started = time.monotonic()
        await self._in(self._beat_exec, self._connect_beat)
        self._last_beat = started
        self.writer.start()
        # a restarted worker (same name) takes its own trials back at once
        mine = await self._in(self._lease_exec, self._leases,
                              lambda s: hosting.own_leases(s, self.worker))  # fmt: skip
        for trial_id in mine:
            await self._adopt(trial_id, reason="server restart")
        self._beat_task = asyncio.get_running_loop().create_task(
            self._beat_loop(), name="sartrust-heartbeat"
        )
        log.info("worker %s hosts trials (shared); %d taken back", self.worker, len(mine))

    def _connect_beat(self) -> None:
        if self._beat_conn is not None:
            with contextlib.suppress(Exception):
                self._beat_conn.close()
            self._beat_conn = None
        conn = self.engine.connect()
        try:
            hosting.register(conn, self.worker, self.hosting.lease_seconds)
        except BaseException:
            conn.close()
            raise
        self._beat_conn = conn

    def _beat(self) -> list[tuple[int, str]]:
        if self._beat_conn is None or self._beat_conn.closed or self._beat_conn.invalidated:
            self._connect_beat()
        assert self._beat_conn is not None
        try:
            return hosting.heartbeat(self._beat_conn, self.worker, self.hosting.lease_seconds)
        except Exception:
            with contextlib.suppress(Exception):
                self._beat_conn.close()
            self._beat_conn = None  # the name lock went with it: take it again next time
            raise

    async def _stop_shared(self) -> None:
        def leave() -> None:
            with self.sessions.begin() as s:
                hosting.release_all(s, self.worker)
            if self._beat_conn is not None:
                with contextlib.suppress(Exception):
                    self._beat_conn.close()
                self._beat_conn = None

        with contextlib.suppress(Exception):  # others then take over at once, not on expiry
            await self._in(self._beat_exec, leave)
        self._beat_exec.shutdown(wait=True)
        self._lease_exec.shutdown(wait=True)

    async def _beat_loop(self) -> None:
        h = self.hosting
        last_sweep = time.monotonic()
        while True:
            await asyncio.sleep(h.renew_seconds)
            sent = time.monotonic()
            try:
                requests = await self._in(self._beat_exec, self._beat)
            except Exception as exc:
                late = time.monotonic() - self._last_beat
                log.warning("worker %s: heartbeat failed (%s), %.1f s since the last", self.worker,
                            exc, late)  # fmt: skip
                if late > h.lease_seconds - h.fence_margin and not self._fenced:
                    self._fence()
                continue
            if sent - self._last_beat > h.lease_seconds and not self._fenced:
                # no beat for a whole lease (the process was frozen, say): others may have
                # taken our trials over meanwhile, so stop hosting (the commits' lease check
                # refuses our rows for those trials in any case)
                self._fence()
            self._last_beat = sent
            try:
                if self._fenced:
                    await self._in(
                        self._lease_exec,
                        self._leases,
                        lambda s: hosting.release(
                            s, self.worker, hosting.own_leases(s, self.worker)
                        ),
                    )
                    self._fenced = False
                for trial_id, request in requests:
                    await self._on_request(trial_id, request)
                if sent - last_sweep >= h.sweep_seconds:
                    last_sweep = sent
                    await self._sweep_orphans()
            except Exception:
                log.exception("worker %s: lease work failed", self.worker)

    def _fence(self) -> None:
        """We may have lost our leases: stop hosting before anyone may take them over."""
        log.error("worker %s: no heartbeat for too long; dropping its %d rooms", self.worker,
                  len(self.rooms))  # fmt: skip
        self._fenced = True
        for token, room in list(self.rooms.items()):
            clock = self.clocks.get(self.period_for(room.tick_rate))
            if clock is not None:
                clock.remove(room)
            room.close_all(CLOSE_SERVICE_RESTART)
            del self.rooms[token]

    @property
    def fenced(self) -> bool:
        return self._fenced

    def _room_of(self, trial_id: int) -> TrialRoom | None:
        for room in self.rooms.values():
            if room.trial_id == trial_id:
                return room
        return None

    async def _on_request(self, trial_id: int, request: str) -> None:
        room = self._room_of(trial_id)
        if request.startswith(hosting.STOP):
            if room is None:
                found = await self._adopt(trial_id)
                room = found if isinstance(found, TrialRoom) else None
            if room is not None:
                self._stop_room(room, request[len(hosting.STOP) :])
            await self._in(self._lease_exec, self._leases,
                           lambda s: hosting.clear_request(s, self.worker, trial_id))  # fmt: skip
            return
        # a handover: another worker has this trial's participant on its socket
        if room is not None and room.connections:
            await self._in(self._lease_exec, self._leases,
                           lambda s: hosting.clear_request(s, self.worker, trial_id))  # fmt: skip
            return
        if room is not None:
            clock = self.clocks.get(self.period_for(room.tick_rate))
            if clock is not None:
                clock.remove(room)
            self.rooms.pop(room.token, None)
        await self.writer.flush()  # everything of the room is in the log before the next host
        await self._in(self._lease_exec, self._leases,
                       lambda s: hosting.release(s, self.worker, [trial_id]))  # fmt: skip
        log.info("worker %s handed trial %s over", self.worker, trial_id)

    def _stop_room(self, room: TrialRoom, reason: str, *, notify: bool = True) -> None:
        if room.status in LIVE_STATUSES and not room.failed:
            room.transition(TrialStatus.INVALID, reason)
            if notify:
                room.broadcast(
                    p.dump(p.ErrorMessage(code=p.TRIAL_CLOSED, message="this trial was ended"))
                )
        room.close_all(CLOSE_TRIAL_CLOSED)

    async def stop_trials(self, trial_ids: list[int], reason: str, *, notify: bool = True) -> None:
        """Mark these trials invalid wherever they are hosted (this worker, another one, or
        none yet) and close their sockets (``notify``: with a ``trial_closed`` error first)."""
        for trial_id in trial_ids:
            room = self._room_of(trial_id)
            if room is None and self.shared:
                found = await self._adopt(trial_id, stop=reason)
                room = found if isinstance(found, TrialRoom) else None
            if room is not None:
                self._stop_room(room, reason, notify=notify)

    async def stop_trial(self, token: str, reason: str) -> bool:
        """Mark the live trial of ``token`` invalid wherever it is hosted, telling its
        participant (``trial_closed``) and closing their sockets; False if it is not live."""
        room = self.room(token)
        if room is not None:
            if room.status not in LIVE_STATUSES or room.failed:
                return False
            self._stop_room(room, reason)
            return True
        if not self.shared:
            return False
        trial = await self.read(lambda s: trials_repo.trial_by_token(s, token))
        if trial is None or trial.status not in LIVE_STATUSES:
            return False
        await self.stop_trials([trial.id], reason)
        return True

    async def _sweep_orphans(self) -> None:
        h = self.hosting
        found = await self._in(
            self._lease_exec,
            self._leases,
            lambda s: hosting.orphans(s, pause_limit=self.live.pause_limit, grace=h.lease_seconds),
        )
        for trial_id in found:
            if self._room_of(trial_id) is not None:
                continue
            room = await self._adopt(trial_id, reason="host lost")
            if isinstance(room, TrialRoom) and room.status is TrialStatus.PENDING:
                room.transition(TrialStatus.INVALID, "never connected within the pause limit")

    async def _take_and_wait(self, trial_id: int) -> TrialRoom | Busy | None:
        deadline = time.monotonic() + self.hosting.wait
        while True:
            found = await self._adopt(trial_id, ask=True, reason="host lost")
            if not isinstance(found, hosting.Taken):
                return found
            if found.holder is None:  # closed meanwhile
                return None
            if time.monotonic() >= deadline:
                return Busy(found.holder)
            await asyncio.sleep(min(0.25, self.hosting.renew_seconds / 4))

    async def _adopt(
        self,
        trial_id: int,
        *,
        ask: bool = False,
        stop: str | None = None,
        reason: str = "host lost",
    ) -> TrialRoom | hosting.Taken:
        """Take ``trial_id``'s lease if nobody alive holds it and rebuild its room from the log
        (in the lease thread); the room, or who holds the trial (``Taken``). With ``stop``, a
        trial another worker hosts is asked to stop instead."""

        def work() -> tuple[hosting.Taken, TrialRoom | None, str | None]:
            with self.sessions.begin() as s:
                taken = hosting.take(s, trial_id, self.worker, ask=ask and stop is None)
                if stop is not None and taken.holder not in (None, self.worker):
                    hosting.request_stop(s, trial_id, stop)
            if taken.holder != self.worker or taken.trial is None:
                return taken, None, None
            trial = taken.trial
            if trial.status != TrialStatus.PENDING and self.live.restart_policy == "replace":
                # as after a restart under this policy: interrupted, a clean replacement, and
                # the lease given up, in one transaction (failing, it is all left to a retry)
                try:
                    recovery.interrupt(
                        self,
                        trial,
                        f"{reason} (policy replace)",
                        also=lambda s: hosting.release(s, self.worker, [trial_id]),
                    )
                except Exception:
                    with self.sessions.begin() as s:
                        hosting.release(s, self.worker, [trial_id])
                    raise
                return hosting.Taken(None, None), None, None
            try:
                room, problem = recovery.restore(self, taken.trial)
            except Exception:
                with self.sessions.begin() as s:
                    hosting.release(s, self.worker, [trial_id])
                raise
            return taken, room, problem

        taken, room, problem = await self._in(self._lease_exec, work)
        if room is None:
            return taken
        existing = self.rooms.get(room.token)
        if existing is not None:
            return existing
        assert taken.trial is not None
        self.rooms[room.token] = room
        ws = recovery.settle(room, TrialStatus(taken.trial.status), problem, reason)
        request = taken.request or ""
        if request.startswith(hosting.STOP) and room.status in LIVE_STATUSES:
            room.transition(TrialStatus.INVALID, request[len(hosting.STOP) :], ws)
        if ws:
            await self.writer.commit(ws)
        log.info("worker %s hosts trial %s from tick %s (%s)", self.worker, trial_id,
                 room.game.tick, room.status)  # fmt: skip
        return room

    def _released(self, room: TrialRoom) -> None:
        """A room left memory: give its lease up (shared hosting)."""
        if not self.shared:
            return
        trial_id = room.trial_id

        async def release() -> None:
            await self.writer.flush()
            await self._in(self._lease_exec, self._leases,
                           lambda s: hosting.release(s, self.worker, [trial_id]))  # fmt: skip

        task = asyncio.get_running_loop().create_task(release())
        task.add_done_callback(lambda t: t.cancelled() or t.exception())
