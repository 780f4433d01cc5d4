"""The live server's core: every trial room of the process and what they share.

:class:`LiveManager` owns every room of the process (trials pending, running, paused, or ended
recently), one :class:`~app.live.rooms.clock.TickClock` per tick period, the database
:class:`~app.live.storage.writer.Writer`, a pool of reader threads (database reads never run on the
event loop), a worker process for model fits, and a sweeper that invalidates trials paused past
``pause_limit``. Recovery after a restart is :mod:`app.live.trials.recovery`; so is the revival of a
trial stopped by a refused commit (full disk, read-only database, writer process killed): once
the database can be written again, its room is rebuilt from what was committed and waits,
paused, for its participant's reconnect (:class:`app.live.trials.revival.Revival`).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Coroutine
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from typing import Any, TypeVar

from sqlalchemy import Engine
from sqlalchemy.orm import Session

from app.constants import (
    TOKEN_MAX_LENGTH,
    TOKEN_MIN_LENGTH,
)
from app.data.db import session_factory
from app.data.models import LIVE_STATUSES, Trial, TrialStatus
from app.data.repositories import trials as trials_repo
from app.i18n import N_
from app.live.hosting.leases import HostingSettings
from app.live.hosting.locks import Locks
from app.live.hosting.parent_death import fit_worker_start
from app.live.loop_care import LoopCare
from app.live.metrics import LiveMetrics
from app.live.policy import apply_policy, grace_of, policy_of
from app.live.refs import (
    CLOSE_SERVICE_RESTART,
    CLOSE_TRY_AGAIN,
    DEFAULT_AUTONOMY,
    Busy,
    ClosedTrial,
    TrialRef,
)
from app.live.rooms import messages as p
from app.live.rooms.clock import Clock, TickClock, WallClock
from app.live.rooms.connection import CLOSE_GOING_AWAY, CLOSE_TRIAL_CLOSED
from app.live.rooms.controller import ControllerRegistry
from app.live.rooms.room import TrialRoom
from app.live.settings import LiveSettings
from app.live.storage.writer import Writer, is_lease_lost, is_transient
from app.live.trials import recovery
from app.live.trials.factory import TrialFactory
from app.live.trials.revival import Revival
from app.live.trials.takeover import SharedHosting

T = TypeVar("T")

log = logging.getLogger(__name__)


class LiveManager:
    """Every live trial of this server process."""

    def __init__(
        self,
        *,
        engine: Engine,
        live: LiveSettings,
        metrics: LiveMetrics | None = None,
        sqlite_synchronous: str = "FULL",
        clock: Clock | None = None,
        hosting: HostingSettings | None = None,
        port: int | None = None,
        controllers: ControllerRegistry | None = None,
    ) -> None:
        self.engine = engine
        #: the trial controllers this server builds and recovers, by name
        self.controllers = controllers or ControllerRegistry()
        self.hosting = hosting or HostingSettings()
        self.shared = self.hosting.shared
        #: this worker's name in the hosting tables (shared hosting)
        self.worker = self.hosting.name(port)
        self.live = live
        self.metrics = metrics or LiveMetrics()
        self.clock: Clock = clock or WallClock()
        self.sessions = session_factory(engine)
        self.writer = Writer(
            engine,
            self.metrics,
            mode=live.writer,
            sqlite_synchronous=sqlite_synchronous,
            sync_delay=live.disk_sync_delay,
            checkpoint_interval=live.wal_checkpoint_interval or None,
            lease_holder=self.worker if self.shared else None,
            commit_interval=live.commit_interval,
        )
        self.rooms: dict[str, TrialRoom] = {}
        self.aliases: dict[str, str] = {}  # token of an interrupted trial -> its replacement's
        self.clocks: dict[float, TickClock] = {}
        self._sweeper: asyncio.Task[None] | None = None
        self._gc_task: asyncio.Task[None] | None = None
        self._process_settings: tuple[float, tuple[int, ...]] | None = None
        self._monitor: asyncio.Task[None] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._readers = ThreadPoolExecutor(max_workers=2, thread_name_prefix="sartrust-read")
        self._fitter: Executor | None = None
        #: shared hosting: this worker's heartbeat and trial leases
        self.leases = SharedHosting(self)
        #: named locks that hold across workers under shared hosting (app/live/hosting/locks.py)
        self.locks = Locks(engine, shared=self.shared)
        #: futures resolved at the next status change of any room (see :meth:`status_change`)
        self._status_waiters: list[asyncio.Future[TrialRoom]] = []
        self.loop_care = LoopCare(self)
        #: new trials and the rooms of trials, new or recovered
        self.trials = TrialFactory(self)
        #: trials stopped by a refused commit, rebuilt once the database takes writes again
        self.revival = Revival(self, self._readers)
        #: told (trial id, policy) when a disconnect policy is applied (the studies end a
        #: participation under ``end``)
        self.disconnect_hooks: list[Callable[[int, dict[str, Any]], Coroutine[Any, Any, None]]] = []
        self._hook_tasks: set[asyncio.Task[None]] = set()

    # -- lifecycle ---------------------------------------------------------------------------
    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        # process-wide settings this server changes, given back by stop()
        self._process_settings = (sys.getswitchinterval(), gc.get_threshold())
        if self.live.switch_interval is not None:
            # the writer thread gets the GIL back within this after each driver call
            sys.setswitchinterval(self.live.switch_interval)
        if self.shared:
            await self.leases.start()
        else:
            self.writer.start()
            recovery.recover(self)
        self._sweeper = self._loop.create_task(self._sweep(), name="sartrust-sweeper")
        if isinstance(self.clock, WallClock):
            self._monitor = self._loop.create_task(self.loop_care.watch(), name="sartrust-loop-lag")
        if self.live.gc_tuning:
            self._gc_task = self._loop.create_task(self.loop_care.collect(), name="sartrust-gc")

    async def stop(self) -> None:
        for task in (self._sweeper, self._gc_task, self._monitor):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        await self.leases.stop_heartbeat()
        await self.revival.stop()
        if self._process_settings is not None:
            switch_interval, gc_threshold = self._process_settings
            self._process_settings = None
            if self.live.gc_tuning:
                gc.unfreeze()
            gc.set_threshold(*gc_threshold)
            sys.setswitchinterval(switch_interval)
        for clock in self.clocks.values():
            await clock.stop()
        await self.writer.flush()
        for room in self.rooms.values():
            room.close_all(CLOSE_GOING_AWAY)
        await asyncio.sleep(0)  # let the senders close their sockets
        await self.writer.stop()
        if self.shared:
            await self.leases.stop()
        self._readers.shutdown(wait=True)
        self.locks.close()
        if self._fitter is not None:
            self._fitter.shutdown(wait=True)
            self._fitter = None

    def lock(self, kind: str, key: str) -> contextlib.AbstractAsyncContextManager[None]:
        """``async with manager.lock("participant", code):`` one holder at a time, on every
        worker of the database under shared hosting (:mod:`app.live.hosting.locks`)."""
        return self.locks.hold(kind, key)

    def loop_time(self) -> float:
        """Wall time for the live server's timing (monotonic, ns resolution)."""
        return self.clock.now()

    # -- work off the event loop -------------------------------------------------------------
    async def read(self, query: Callable[[Session], T]) -> T:
        """``query(session)`` in a reader thread: a database read never blocks the ticks.

        Objects it returns are detached from their (closed) session: load what you need inside.
        """

        def run() -> T:
            with self.sessions() as s:
                return query(s)

        return await asyncio.get_running_loop().run_in_executor(self._readers, run)

    def _compute_executor(self) -> Executor:
        if self._fitter is None:
            if self.live.compute == "process":
                context = multiprocessing.get_context("spawn")  # no fork of a threaded server
                self._fitter = ProcessPoolExecutor(
                    max_workers=1,
                    mp_context=context,
                    initializer=fit_worker_start,  # dies with the server; deaf to SIGTERM
                    initargs=(os.getpid(),),
                )
            else:
                self._fitter = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sartrust-fit")
        return self._fitter

    def warm_compute(self) -> None:
        """Start the worker process now (it takes seconds to import), e.g. when a participant
        begins the practice whose fit follows; returns at once."""
        if self._fitter is None:
            self._compute_executor().submit(int)

    async def compute(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` (pure, picklable) in the worker process: model fits hold the GIL for
        long stretches, which would stall every room's tick in a thread."""
        executor = self._compute_executor()
        return await asyncio.get_running_loop().run_in_executor(executor, fn, *args)

    # -- lookups ----------------------------------------------------------------------------
    def room(self, token: str) -> TrialRoom | None:
        token = self.aliases.get(token, token)
        return self.rooms.get(token)

    async def resolve(self, token: str) -> TrialRoom | ClosedTrial | None:
        """The room of ``token`` (following replacements), a closed trial's summary, or None."""
        room = self.room(token)
        if room is not None:
            return room
        if not isinstance(token, str) or not TOKEN_MIN_LENGTH <= len(token) <= TOKEN_MAX_LENGTH:
            return None

        def lookup(s: Session) -> str | ClosedTrial | None:
            trial = trials_repo.trial_by_token(s, token)
            if trial is None:
                return None
            trial = trials_repo.latest_trial(s, trial)
            if trial.token in self.rooms:
                return trial.token
            outcome = trials_repo.outcome_of(s, trial.id)
            return ClosedTrial(
                trial.id,
                trial.token,
                trial.status,
                trial.tick,
                trial.time,
                outcome.data if outcome is not None else None,
            )

        found = await self.read(lookup)
        if isinstance(found, str):
            return self.rooms.get(found)
        return found

    async def host(self, token: str) -> TrialRoom | ClosedTrial | Busy | None:
        """Like :meth:`resolve`, for a participant's socket: under shared hosting a live trial
        that no room of this process holds is taken over (its lease taken, its room rebuilt
        from the log), waiting for its host to hand it over if one is alive."""
        for _ in range(3):  # a trial taken over under policy replace leads to its replacement
            found = await self.resolve(token)
            if (
                not self.shared
                or not isinstance(found, ClosedTrial)
                or found.status not in LIVE_STATUSES
            ):
                return found
            result = await asyncio.shield(self.leases.take(found.trial_id))
            if isinstance(result, TrialRoom | Busy):
                return result
        return await self.resolve(token)  # it closed meanwhile

    def period_for(self, tick_rate: float) -> float:
        return 1.0 / (tick_rate * self.live.time_scale)

    # -- creating ------------------------------------------------------------------------------
    def expedite(self, room: TrialRoom) -> None:
        """Tick ``room`` at its clock's next slot (an input is waiting)."""
        clock = self.clocks.get(self.period_for(room.tick_rate))
        if clock is not None:
            clock.expedite(room)

    def on_room_status(self, room: TrialRoom, old: TrialStatus, new: TrialStatus) -> None:
        """A room changed status: its clock, its revival or fencing, the status waiters."""
        period = self.period_for(room.tick_rate)
        clock = self.clocks.get(period)
        refused = self.writer.failing_commit  # set while a refused commit fails its rooms
        if room.failed and refused is not None and is_transient(refused):
            self.revival.schedule(room)
        elif room.failed and is_lease_lost(refused) and self.shared and not self.leases.fenced:
            # cut off long enough to lose a lease: stop hosting, start afresh
            self.leases.fence("a commit found a lease taken over")
        if new is TrialStatus.RUNNING and not room.failed:
            if clock is None:
                clock = self.clocks[period] = TickClock(
                    period, metrics=self.metrics, submit=self.writer.submit, clock=self.clock
                )
                clock.start()
            clock.add(room)
        elif clock is not None:
            clock.remove(room)
        waiters, self._status_waiters = self._status_waiters, []
        for waiter in waiters:
            if not waiter.done():
                waiter.set_result(room)

    # -- trials and rooms (app/live/trials/factory.py) ------------------------------------------
    def make_room(self, trial: Trial) -> TrialRoom:
        """``trial``'s room, registered."""
        return self.trials.make_room(trial)

    def build_room(self, trial: Trial) -> TrialRoom:
        """``trial``'s room at tick 0, not registered (any thread)."""
        return self.trials.build_room(trial)

    def insert_trial(self, fields: dict[str, Any], *, replaces_id: int | None = None) -> Trial:
        """Write a new pending trial (blocking: the writer thread or start-up)."""
        return self.trials.insert_trial(fields, replaces_id=replaces_id)

    async def status_change(self) -> TrialRoom:
        """Wait for the next status change of any room (or its failure); that room."""
        waiter: asyncio.Future[TrialRoom] = asyncio.get_running_loop().create_future()
        self._status_waiters.append(waiter)
        return await waiter

    async def wait_status(self, room: TrialRoom, *statuses: TrialStatus) -> None:
        """Return once ``room`` is in one of ``statuses`` (at once if it is already)."""
        while room.status not in statuses:
            await self.status_change()

    # -- ending and dropping rooms ------------------------------------------------------------
    def room_of(self, trial_id: int) -> TrialRoom | None:
        for room in self.rooms.values():
            if room.trial_id == trial_id:
                return room
        return None

    def forget_room(self, room: TrialRoom) -> None:
        """Take ``room`` off its tick clock and out of memory (its sockets stay as they are)."""
        clock = self.clocks.get(self.period_for(room.tick_rate))
        if clock is not None:
            clock.remove(room)
        self.rooms.pop(room.token, None)

    def stop_room(self, room: TrialRoom, reason: str, *, notify: bool = True) -> None:
        """Mark ``room``'s trial invalid if it is live (``notify``: telling its participant with
        a ``trial_closed`` error first) and close its sockets."""
        if room.status in LIVE_STATUSES and not room.failed:
            room.transition(TrialStatus.INVALID, reason)
            if notify:
                room.broadcast(
                    p.dump(p.ErrorMessage(code=p.TRIAL_CLOSED, message=N_("this trial was ended")))
                )
        room.close_all(CLOSE_TRIAL_CLOSED)

    async def stop_trials(self, trial_ids: list[int], reason: str, *, notify: bool = True) -> None:
        """Mark these trials invalid wherever they are hosted (this worker, another one, or
        none yet) and close their sockets (``notify``: with a ``trial_closed`` error first)."""
        for trial_id in trial_ids:
            room = self.room_of(trial_id)
            if room is None and self.shared:
                found = await self.leases.adopt(trial_id, stop=reason)
                room = found if isinstance(found, TrialRoom) else None
            if room is not None:
                self.stop_room(room, reason, notify=notify)

    async def stopped_for_good(self, trial_ids: list[int]) -> bool:
        """Wait until none of these trials (stopped with :meth:`stop_trials`) writes anything
        more: this worker's rooms of them have their last write sets committed (the writer
        commits in order); under shared hosting, those another worker hosts are marked stopped
        in the database by their host, its last write (polled, for at most the hosting wait).
        False when a host did not stop its trial within that wait."""
        await self.writer.flush()
        remote = [t for t in trial_ids if self.room_of(t) is None]
        if not self.shared or not remote:
            return True
        deadline = time.monotonic() + self.hosting.wait

        def live(s: Session) -> int:
            return len(trials_repo.live_among(s, remote))

        while await self.read(live):
            if time.monotonic() >= deadline:
                return False
            await asyncio.sleep(min(0.25, self.hosting.renew_seconds / 4))
        return True

    async def stop_trial(self, token: str, reason: str) -> bool:
        """Mark the live trial of ``token`` invalid wherever it is hosted, telling its
        participant (``trial_closed``) and closing their sockets; False if it is not live."""
        room = self.room(token)
        if room is not None:
            if room.status not in LIVE_STATUSES or room.failed:
                return False
            self.stop_room(room, reason)
            return True
        if not self.shared:
            return False
        trial = await self.read(lambda s: trials_repo.trial_by_token(s, token))
        if trial is None or trial.status not in LIVE_STATUSES:
            return False
        await self.stop_trials([trial.id], reason)
        return True

    @property
    def fenced(self) -> bool:
        """Whether this worker stopped hosting, its heartbeat late (shared hosting)."""
        return self.leases.fenced

    def _released(self, room: TrialRoom) -> None:
        if self.shared:  # another worker may host it now
            self.leases.released(room)

    def _disconnected(self, room: TrialRoom) -> None:
        """A paused room past its grace: its disconnect policy, and the hooks told of it."""
        action = apply_policy(room)
        log.info("trial %s: disconnect policy %s applied", room.trial_id, action)
        for hook in self.disconnect_hooks:
            task: asyncio.Task[None] = asyncio.get_running_loop().create_task(
                hook(room.trial_id, policy_of(room))
            )
            self._hook_tasks.add(task)
            task.add_done_callback(self._hook_done)

    def _hook_done(self, task: asyncio.Task[None]) -> None:
        self._hook_tasks.discard(task)
        if not task.cancelled() and task.exception() is not None:
            log.error("a disconnect hook failed", exc_info=task.exception())

    async def _sweep(self) -> None:
        interval = min(1.0, self.live.pause_limit / 4)
        while True:
            await self.clock.sleep(interval)
            now = self.loop_time()
            for token, room in list(self.rooms.items()):
                if room.failed:  # its state in the database is what counts: not swept
                    if not room.connections and room.trial_id not in self.revival:
                        del self.rooms[token]
                        self._released(room)  # another worker may resume it from the log
                    continue
                if room.status in (TrialStatus.PENDING, TrialStatus.PAUSED):
                    idle = now - room.idle_since if room.idle_since is not None else None
                    if room.status is TrialStatus.PENDING:
                        if idle is not None and idle > self.live.pause_limit:
                            reason = "never connected within the pause limit"
                            room.transition(TrialStatus.INVALID, reason)
                    elif room.on_disconnect is None:
                        if idle is not None and idle > self.live.pause_limit:
                            room.transition(
                                TrialStatus.INVALID, "paused longer than the pause limit"
                            )
                    elif idle is not None and idle > grace_of(room, self.live.pause_limit):
                        self._disconnected(room)
                elif (
                    room.ended_at is not None
                    and not room.connections
                    and now - room.ended_at > self.live.ended_grace
                ):
                    del self.rooms[token]
                    self._released(room)


__all__ = [
    "CLOSE_SERVICE_RESTART",
    "CLOSE_TRY_AGAIN",
    "DEFAULT_AUTONOMY",
    "Busy",
    "ClosedTrial",
    "LiveManager",
    "TrialRef",
]
