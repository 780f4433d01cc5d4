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

from sqlalchemy import Connection, Engine, func, select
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
from app.live import hosting, recovery
from app.live import protocol as p
from app.live.clock import Clock, TickClock, WallClock
from app.live.connection import CLOSE_GOING_AWAY, CLOSE_TRIAL_CLOSED
from app.live.controller import make_controller
from app.live.hosting import HostingSettings
from app.live.locks import Locks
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


@dataclass(frozen=True, slots=True)
class TrialRef:
    """A trial created for another worker to host (shared hosting): who plays it connects to
    whichever worker the proxy sends its socket to, and that one takes the lease."""

    trial_id: int
    token: str
    kind: str


class Busy:
    """Another live worker hosts the trial and did not hand it over in time."""

    def __init__(self, holder: str) -> None:
        self.holder = holder


#: close code: the trial is hosted by another worker right now; reconnect (RFC 6455 "try again")
CLOSE_TRY_AGAIN = 1013
#: close code: this worker stops hosting (it lost its lease); reconnect to reach the new host
CLOSE_SERVICE_RESTART = 1012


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
    ) -> None:
        self.engine = engine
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
        # shared hosting: the heartbeat has its own thread and connection (holding the name
        # lock), so a long takeover (replays) never delays it into a false expiry
        self._beat_exec = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sartrust-beat")
        self._lease_exec = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sartrust-lease")
        self._beat_conn: Connection | None = None
        self._beat_task: asyncio.Task[None] | None = None
        self._last_beat = 0.0
        self._fenced = False
        self._taking: dict[int, asyncio.Future[Any]] = {}
        #: named locks that hold across workers under shared hosting (app/live/locks.py)
        self.locks = Locks(engine, shared=self.shared)
        #: futures resolved at the next status change of any room (see :meth:`status_change`)
        self._status_waiters: list[asyncio.Future[TrialRoom]] = []

    # -- lifecycle ---------------------------------------------------------------------------
    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        if self.live.switch_interval is not None:
            # the writer thread gets the GIL back within this after each driver call
            sys.setswitchinterval(self.live.switch_interval)
        if self.shared:
            await self._start_shared()
        else:
            self.writer.start()
            recovery.recover(self)
        self._sweeper = self._loop.create_task(self._sweep(), name="sartrust-sweeper")
        if isinstance(self.clock, WallClock):
            self._monitor = self._loop.create_task(self._watch_loop(), name="sartrust-loop-lag")
        if self.live.gc_tuning:
            self._gc_task = self._loop.create_task(self._gc(), name="sartrust-gc")

    async def stop(self) -> None:
        tasks = (self._sweeper, self._gc_task, self._monitor, self._beat_task)
        for task in (*tasks, *self._revivals.values()):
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
        if self.shared:
            await self._stop_shared()
        self._readers.shutdown(wait=True)
        self.locks.close()
        if self._fitter is not None:
            self._fitter.shutdown(wait=True)
            self._fitter = None

    def lock(self, kind: str, key: str) -> contextlib.AbstractAsyncContextManager[None]:
        """``async with manager.lock("participant", code):`` one holder at a time, on every
        worker of the database under shared hosting (:mod:`app.live.locks`)."""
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
            trial_id = found.trial_id
            pending = self._taking.get(trial_id)
            if pending is None:
                pending = asyncio.ensure_future(self._take_and_wait(trial_id))
                self._taking[trial_id] = pending
                pending.add_done_callback(lambda _, t=trial_id: self._taking.pop(t, None))
            result = await asyncio.shield(pending)
            if isinstance(result, TrialRoom | Busy):
                return result
        return await self.resolve(token)  # it closed meanwhile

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
    ) -> TrialRoom | TrialRef:
        """A new trial (status pending) and its room; it starts when its participant connects.

        Under shared hosting no room is made here: a :class:`TrialRef` (id, token, kind) is
        returned, and the worker the participant's socket reaches hosts the trial.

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
        if self.shared:
            return TrialRef(trial.id, trial.token, trial.kind)
        return self.make_room(trial)

    async def create_demo_trial(self, *, seed: int, **kwargs: Any) -> TrialRoom | TrialRef | None:
        """Like :meth:`create_trial` for ``kind="demo"``; None when the demo cap is reached.

        Under shared hosting the cap counts the live demo trials of every worker, in the
        database, under an advisory lock that makes count and insert one step cluster-wide."""
        if self.shared:
            return await self._create_shared_demo(seed, **kwargs)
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

    async def _create_shared_demo(self, seed: int, **kwargs: Any) -> TrialRef | None:
        from app.game.settings import GameSettings

        gs = kwargs.pop("settings", None) or GameSettings()
        fields = {
            "seed": int(seed),
            "settings": gs.model_dump(mode="json"),
            "autonomy": dict(kwargs.pop("autonomy", None) or DEFAULT_AUTONOMY),
            "repair": {r: sorted(v) for r, v in (kwargs.pop("repair", None) or {}).items()},
            "session_id": kwargs.pop("session_id", None),
            "kind": "demo",
            "label": kwargs.pop("label", None),
            "controller": None,
            "controller_config": {},
        }
        if kwargs:
            raise TypeError(f"unexpected arguments {sorted(kwargs)}")
        self._build_game(fields)
        cap = self.live.demo_max_trials

        def insert() -> TrialRef | None:
            with self.sessions.begin() as s:
                hosting.xact_lock(s, "demo", "demo")
                live = s.scalar(
                    select(func.count())
                    .select_from(Trial)
                    .where(Trial.kind == "demo", Trial.status.in_(LIVE_STATUSES))
                )
                if (live or 0) >= cap:
                    return None
                trial = trials_repo.insert_trial(s, fields, token=new_token())
                return TrialRef(trial.id, trial.token, trial.kind)

        return await self.writer.run_sync(insert)

    def make_room(self, trial: Trial) -> TrialRoom:
        room = self.build_room(trial)
        self.rooms[room.token] = room
        return room

    def build_room(self, trial: Trial) -> TrialRoom:
        """``trial``'s room at tick 0, not registered (any thread: nothing else can reach it)."""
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
                        self._released(room)  # another worker may resume it from the log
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
                    self._released(room)

    # -- shared hosting (several workers, one PostgreSQL database) --------------------------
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
                # as after a restart under this policy: interrupted, a clean replacement
                recovery.interrupt(self, trial, f"{reason} (policy replace)")
                with self.sessions.begin() as s:
                    hosting.release(s, self.worker, [trial_id])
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
                if not self.shared:  # shared: the replacement is hosted where its socket goes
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


__all__ = [
    "CLOSE_SERVICE_RESTART",
    "CLOSE_TRY_AGAIN",
    "DEFAULT_AUTONOMY",
    "Busy",
    "ClosedTrial",
    "LiveManager",
    "TrialRef",
]
