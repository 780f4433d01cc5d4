"""The live server's core: every trial room of the process and what they share.

:class:`LiveManager` owns every room of the process (trials pending, running, paused, or ended
recently), one :class:`~app.live.clock.TickClock` per tick period, the database
:class:`~app.live.writer.Writer`, a pool of reader threads (database reads never run on the
event loop), a worker process for model fits, and a sweeper that invalidates trials paused past
``pause_limit``. Recovery after a restart is :mod:`app.live.recovery`; so is the revival of a
trial stopped by a refused commit (full disk, read-only database, writer process killed): once
the database can be written again, its room is rebuilt from what was committed and waits,
paused, for its participant's reconnect (:meth:`LiveManager._revive`).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import multiprocessing
import secrets
import sys
import time
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, TypeVar

from sqlalchemy import Engine
from sqlalchemy.orm import Session

from app.constants import (
    SESSION_CODE_BYTES,
    TOKEN_MAX_LENGTH,
    TOKEN_MIN_LENGTH,
    TRIAL_TOKEN_BYTES,
)
from app.data.db import session_factory
from app.data.models import LIVE_STATUSES, ParticipantSession, Trial, TrialStatus
from app.data.repositories import trials as trials_repo
from app.live import recovery
from app.live.clock import Clock, TickClock, WallClock
from app.live.connection import CLOSE_GOING_AWAY
from app.live.controller import make_controller
from app.live.metrics import LiveMetrics
from app.live.room import TrialRoom
from app.live.settings import LiveSettings
from app.live.writer import Writer, is_transient

T = TypeVar("T")

log = logging.getLogger(__name__)

DEFAULT_AUTONOMY = {"R1": 0.9, "R2": 0.1}


def new_token() -> str:
    return secrets.token_urlsafe(TRIAL_TOKEN_BYTES)


@dataclass(frozen=True, slots=True)
class ClosedTrial:
    """A trial no room is kept for: over (ended, invalid, interrupted) and evicted."""

    trial_id: int
    token: str
    status: str
    tick: int
    time: float
    outcome: dict[str, Any] | None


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
    ) -> None:
        self.engine = engine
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
        )
        self.rooms: dict[str, TrialRoom] = {}
        self.aliases: dict[str, str] = {}  # token of an interrupted trial -> its replacement's
        self.clocks: dict[float, TickClock] = {}
        self._sweeper: asyncio.Task[None] | None = None
        self._gc_task: asyncio.Task[None] | None = None
        self._monitor: asyncio.Task[None] | None = None
        self._demo_lock = asyncio.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._readers = ThreadPoolExecutor(max_workers=2, thread_name_prefix="sartrust-read")
        self._fitter: Executor | None = None
        self._revivals: dict[int, asyncio.Task[None]] = {}  # trial id -> its revival
        #: futures resolved at the next status change of any room (see :meth:`status_change`)
        self._status_waiters: list[asyncio.Future[TrialRoom]] = []

    # -- lifecycle ---------------------------------------------------------------------------
    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        if self.live.switch_interval is not None:
            # the writer thread gets the GIL back within this after each driver call
            sys.setswitchinterval(self.live.switch_interval)
        self.writer.start()
        recovery.recover(self)
        self._sweeper = self._loop.create_task(self._sweep(), name="sartrust-sweeper")
        if isinstance(self.clock, WallClock):
            self._monitor = self._loop.create_task(self._watch_loop(), name="sartrust-loop-lag")
        if self.live.gc_tuning:
            self._gc_task = self._loop.create_task(self._gc(), name="sartrust-gc")

    async def stop(self) -> None:
        for task in (self._sweeper, self._gc_task, self._monitor, *self._revivals.values()):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        if self.live.gc_tuning:
            gc.unfreeze()
        for clock in self.clocks.values():
            await clock.stop()
        await self.writer.flush()
        for room in self.rooms.values():
            room.close_all(CLOSE_GOING_AWAY)
        await asyncio.sleep(0)  # let the senders close their sockets
        await self.writer.stop()
        self._readers.shutdown(wait=True)
        if self._fitter is not None:
            self._fitter.shutdown(wait=True)
            self._fitter = None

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
                self._fitter = ProcessPoolExecutor(max_workers=1, mp_context=context)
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

    def demo_trials_live(self) -> int:
        return sum(
            1
            for r in self.rooms.values()
            if r.kind == "demo" and r.status in LIVE_STATUSES and not r.failed
        )

    def period_for(self, tick_rate: float) -> float:
        return 1.0 / (tick_rate * self.live.time_scale)

    # -- creating ------------------------------------------------------------------------------
    async def create_session(self, *, kind: str = "demo", external_id: str | None = None) -> int:
        def insert() -> int:
            with self.sessions.begin() as s:
                row = ParticipantSession(
                    code=secrets.token_urlsafe(SESSION_CODE_BYTES),
                    kind=kind,
                    external_id=external_id,
                    data={},
                )
                s.add(row)
                s.flush()
                return row.id

        return await self.writer.run_sync(insert)

    async def create_trial(
        self,
        *,
        seed: int,
        settings: Any = None,
        autonomy: dict[str, float] | None = None,
        repair: dict[str, list[str]] | None = None,
        session_id: int | None = None,
        kind: str = "demo",
        label: str | None = None,
        controller: str | None = None,
        controller_config: dict[str, Any] | None = None,
    ) -> TrialRoom:
        """A new trial (status pending) and its room; it starts when its participant connects.

        ``settings`` is an ``app.game.settings.GameSettings`` (default: the SPEC's); ``autonomy``
        maps each robot to its initial level; ``repair`` each robot to its initial strategies;
        ``controller`` names a registered :class:`~app.live.controller.TrialController`.
        """
        from app.game.settings import GameSettings

        gs = settings if settings is not None else GameSettings()
        make_controller(controller, controller_config)  # fail now on an unknown name
        fields = {
            "seed": int(seed),
            "settings": gs.model_dump(mode="json"),
            "autonomy": dict(autonomy or DEFAULT_AUTONOMY),
            "repair": {r: sorted(v) for r, v in (repair or {}).items()},
            "session_id": session_id,
            "kind": kind,
            "label": label,
            "controller": controller,
            "controller_config": dict(controller_config or {}),
        }
        # build the game first: bad settings/autonomy fail before anything is written
        self._build_game(fields)
        trial = await self.writer.run_sync(lambda: self.insert_trial(fields))
        return self.make_room(trial)

    async def create_demo_trial(self, *, seed: int, **kwargs: Any) -> TrialRoom | None:
        """Like :meth:`create_trial` for ``kind="demo"``; None when the demo cap is reached."""
        async with self._demo_lock:
            if self.demo_trials_live() >= self.live.demo_max_trials:
                return None
            return await self.create_trial(seed=seed, kind="demo", **kwargs)

    def insert_trial(self, fields: dict[str, Any], *, replaces_id: int | None = None) -> Trial:
        """Write a new pending trial (blocking: call it in the writer thread or at start-up)."""
        with self.sessions.begin() as s:
            return trials_repo.insert_trial(s, fields, token=new_token(), replaces_id=replaces_id)

    @staticmethod
    def _build_game(fields: dict[str, Any]) -> Any:
        from app.game.engine import Game
        from app.game.scenario import generate_scenario
        from app.game.settings import GameSettings

        gs = GameSettings.model_validate(fields["settings"])
        seed = int(fields["seed"])
        game = Game(generate_scenario(seed, gs), gs, dict(fields["autonomy"]), seed)
        for robot, strategies in (fields.get("repair") or {}).items():
            if strategies:
                game.set_repair(robot, strategies)
        return game

    def make_room(self, trial: Trial) -> TrialRoom:
        fields = {
            "seed": trial.seed,
            "settings": trial.settings,
            "autonomy": trial.autonomy,
            "repair": trial.repair,
        }
        name, config = trial.controller, dict(trial.controller_config or {})
        room = TrialRoom(
            trial_id=trial.id,
            token=trial.token,
            kind=trial.kind,
            game=self._build_game(fields),
            status=TrialStatus(trial.status),
            live=self.live,
            metrics=self.metrics,
            submit=self.writer.submit,
            on_status=self._on_status,
            controller=make_controller(trial.controller, trial.controller_config),
            controller_config=dict(trial.controller_config or {}),
            loop_time=self.loop_time,
            rebuild=lambda: (self._build_game(fields), make_controller(name, config)),
        )
        self.rooms[room.token] = room
        return room

    # -- status changes -------------------------------------------------------------------------
    def _on_status(self, room: TrialRoom, old: TrialStatus, new: TrialStatus) -> None:
        period = self.period_for(room.tick_rate)
        clock = self.clocks.get(period)
        refused = self.writer.failing_commit  # set while a refused commit fails its rooms
        if room.failed and refused is not None and is_transient(refused):
            self._schedule_revival(room)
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

    async def status_change(self) -> TrialRoom:
        """Wait for the next status change of any room (or its failure); that room."""
        waiter: asyncio.Future[TrialRoom] = asyncio.get_running_loop().create_future()
        self._status_waiters.append(waiter)
        return await waiter

    async def wait_status(self, room: TrialRoom, *statuses: TrialStatus) -> None:
        """Return once ``room`` is in one of ``statuses`` (at once if it is already)."""
        while room.status not in statuses:
            await self.status_change()

    async def _sweep(self) -> None:
        interval = min(1.0, self.live.pause_limit / 4)
        while True:
            await self.clock.sleep(interval)
            now = self.loop_time()
            for token, room in list(self.rooms.items()):
                if room.failed:  # its state in the database is what counts: not swept
                    if not room.connections and room.trial_id not in self._revivals:
                        del self.rooms[token]
                    continue
                if room.status in (TrialStatus.PENDING, TrialStatus.PAUSED):
                    if (
                        room.idle_since is not None
                        and now - room.idle_since > self.live.pause_limit
                    ):
                        reason = (
                            "never connected within the pause limit"
                            if room.status is TrialStatus.PENDING
                            else "paused longer than the pause limit"
                        )
                        room.transition(TrialStatus.INVALID, reason)
                elif (
                    room.ended_at is not None
                    and not room.connections
                    and now - room.ended_at > self.live.ended_grace
                ):
                    del self.rooms[token]

    # -- revival after a refused commit ---------------------------------------------------------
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
            if self.rooms.get(room.token) is room:
                del self.rooms[room.token]
            if trial is None or TrialStatus(trial.status) not in LIVE_STATUSES:
                return  # it was over in the database: the token leads to its record
            reason = "resumed after a storage failure"
            if TrialStatus(trial.status) is TrialStatus.PENDING:
                self.make_room(trial)
            elif self.live.restart_policy == "replace":
                new = await self.writer.run_sync(
                    lambda: recovery.interrupt(self, trial, f"{reason} (policy replace)")
                )
                self.make_room(new)
                self.aliases[trial.token] = new.token
            else:
                revived, rows = recovery.resume(self, trial, reason)
                try:
                    await self.writer.commit(rows)
                except Exception as exc:  # refused again: the next revival starts over
                    revived.failed = True
                    self._revivals.pop(room.trial_id, None)
                    if is_transient(exc):
                        self._schedule_revival(revived)
                    return
        except Exception:
            log.exception("trial %s could not be revived", room.trial_id)
        finally:
            if self._revivals.get(room.trial_id) is asyncio.current_task():
                del self._revivals[room.trial_id]

    async def _watch_loop(self, interval: float = 0.05) -> None:
        """The event loop's saturation: every ``interval`` s, how late a timer fired (lag) and
        the share of the window its thread was on the CPU (busy; near 1 = saturated)."""
        metrics = self.metrics
        wall, cpu = time.monotonic(), time.thread_time()
        while True:
            await asyncio.sleep(interval)
            now, used = time.monotonic(), time.thread_time()
            metrics.loop_lag.add(max(0.0, now - wall - interval))
            metrics.loop_busy.add(min(1.0, (used - cpu) / max(now - wall, 1e-9)))
            wall, cpu = now, used

    async def _gc(self) -> None:
        """Keep the cyclic garbage collector out of the ticks.

        Per tick the rooms make much short-lived, acyclic garbage (views, patches), freed by
        reference counting; the cyclic collector's full passes over every live game's state
        would stall the loop for tens of ms. So: collect the young generations rarely, and
        every ``gc_freeze_interval`` seconds move the survivors (the games' long-lived state) to
        the permanent generation, which passes skip. When no trial is running, unfreeze and
        collect everything, so the cycles of finished trials are reclaimed.
        """
        gc.set_threshold(20_000, 50, 1000)
        gc.freeze()
        while True:
            await asyncio.sleep(self.live.gc_freeze_interval)
            if any(r.status is TrialStatus.RUNNING for r in self.rooms.values()):
                gc.freeze()
            else:
                gc.unfreeze()
                gc.collect()
                gc.freeze()


__all__ = ["DEFAULT_AUTONOMY", "ClosedTrial", "LiveManager"]
