"""The live server's core: trial rooms, the tick clocks that step them, recovery after a restart.

:class:`LiveManager` owns every room of the process (trials pending, running, paused, or ended
recently), one :class:`TickClock` per tick period, the database :class:`~app.live.writer.Writer`
and a sweeper that invalidates trials paused past ``pause_limit``.

One clock steps all rooms that share a period at the same instants: every tick it steps each
running room in turn (inputs queued since the last tick are applied now), collects all their rows
into one write set, and hands it to the writer, which commits it in one transaction in its thread
and only then sends the acks and tick messages. The clock does not wait for the commit: stepping
and writing overlap, and if writes fall behind, the writer commits several ticks at once.

After a restart :meth:`LiveManager.recover` takes every trial the database still lists as
running or paused and, by the restart policy, replays it from its seed and logged inputs up to
its last committed tick (``resume``; it waits paused for its participant) or marks it
interrupted and creates a clean replacement with the same seed, settings and autonomy that the
old token leads to (``replace``).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import secrets
import sys
import time
from collections import defaultdict
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Engine, func, select
from sqlalchemy.orm import Session

from app.data.db import session_factory
from app.data.models import (
    LIVE_STATUSES,
    AutonomyChange,
    GameEventRow,
    OutcomeRow,
    ParticipantSession,
    RelationalEventRow,
    Trial,
    TrialInput,
    TrialStatus,
    TrialTransition,
    utcnow,
)
from app.live import protocol as p
from app.live.controller import make_controller
from app.live.metrics import LiveMetrics
from app.live.room import CLOSE_GOING_AWAY, TrialRoom
from app.live.settings import LiveSettings
from app.live.writer import Writer, WriteSet

log = logging.getLogger(__name__)

DEFAULT_AUTONOMY = {"R1": 0.9, "R2": 0.1}


def new_token() -> str:
    return secrets.token_urlsafe(24)


@dataclass(frozen=True, slots=True)
class ClosedTrial:
    """A trial no room is kept for: over (ended, invalid, interrupted) and evicted."""

    trial_id: int
    token: str
    status: str
    tick: int
    time: float
    outcome: dict[str, Any] | None


class TickClock:
    """Steps its rooms every ``period`` wall seconds.

    The period is cut into ``phases`` slots (about 10 ms each at 10 Hz); a room joins the
    least-loaded slot when it starts running, and the rooms of one slot are stepped together at
    the slot's instant, their rows committed in one transaction. Spreading rooms over the period
    keeps each room's tick close to its own schedule however many rooms there are (stepping 500
    rooms at one instant would make the last one tens of ms late every tick).
    """

    MIN_SLOT = 0.005  # s

    def __init__(self, period: float, manager: LiveManager, phases: int | None = None) -> None:
        self.period = period
        self.manager = manager
        if phases is None:
            phases = max(1, min(10, int(period / self.MIN_SLOT)))
        self.phases = phases
        self.slots: list[dict[int, TrialRoom]] = [{} for _ in range(phases)]
        self._slot_of: dict[int, int] = {}
        self.task: asyncio.Task[None] | None = None

    @property
    def rooms(self) -> dict[int, TrialRoom]:
        return {rid: room for slot in self.slots for rid, room in slot.items()}

    def add(self, room: TrialRoom) -> None:
        if room.trial_id in self._slot_of:
            return
        i = min(range(self.phases), key=lambda j: len(self.slots[j]))
        self.slots[i][room.trial_id] = room
        self._slot_of[room.trial_id] = i

    def remove(self, room: TrialRoom) -> None:
        i = self._slot_of.pop(room.trial_id, None)
        if i is not None:
            self.slots[i].pop(room.trial_id, None)

    def start(self) -> None:
        self.task = asyncio.get_running_loop().create_task(
            self._run(), name=f"sartrust-clock-{self.period:g}"
        )

    async def stop(self) -> None:
        if self.task is not None:
            self.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self.task
            self.task = None

    async def _run(self) -> None:
        clock = time.monotonic  # not loop.time(): uvloop's is cached per iteration, in ms
        metrics = self.manager.metrics
        step = self.period / self.phases
        scheduled = clock()
        i = 0
        while True:
            delay = scheduled - clock()
            if delay > 0:
                await asyncio.sleep(delay)
            rooms = self.slots[i]
            if rooms:
                start = clock()
                batch = WriteSet()
                lateness = metrics.tick_lateness
                for room in list(rooms.values()):
                    if room.status is not TrialStatus.RUNNING or room.failed:
                        continue
                    now = clock()
                    lateness.add(now - scheduled)
                    try:
                        room.step(batch, now)
                    except Exception as exc:
                        log.exception("trial %s: step failed", room.trial_id)
                        room.fail(exc)
                if batch:
                    self.manager.writer.submit(batch)
                metrics.step_seconds.add(clock() - start)
            i = (i + 1) % self.phases
            scheduled += step
            behind = clock() - scheduled
            if behind > self.period:  # more than a whole period behind: give missed ticks up
                skipped = int(behind // step)
                metrics.skipped_ticks += skipped
                scheduled += skipped * step
                i = (i + skipped) % self.phases


class LiveManager:
    """Every live trial of this server process."""

    def __init__(
        self,
        *,
        engine: Engine,
        live: LiveSettings,
        metrics: LiveMetrics | None = None,
        sqlite_synchronous: str = "FULL",
    ) -> None:
        self.engine = engine
        self.live = live
        self.metrics = metrics or LiveMetrics()
        self.sessions = session_factory(engine)
        self.writer = Writer(
            engine, self.metrics, mode=live.writer, sqlite_synchronous=sqlite_synchronous
        )
        self.rooms: dict[str, TrialRoom] = {}
        self.aliases: dict[str, str] = {}  # token of an interrupted trial -> its replacement's
        self.clocks: dict[float, TickClock] = {}
        self._sweeper: asyncio.Task[None] | None = None
        self._gc_task: asyncio.Task[None] | None = None
        self._demo_lock = asyncio.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None

    # -- lifecycle ---------------------------------------------------------------------------
    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        if self.live.switch_interval is not None:
            # the writer thread gets the GIL back within this after each driver call
            sys.setswitchinterval(self.live.switch_interval)
        self.writer.start()
        self.recover()
        self._sweeper = self._loop.create_task(self._sweep(), name="sartrust-sweeper")
        if self.live.gc_tuning:
            self._gc_task = self._loop.create_task(self._gc(), name="sartrust-gc")

    async def stop(self) -> None:
        for task in (self._sweeper, self._gc_task):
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

    @staticmethod
    def loop_time() -> float:
        """Wall time for the live server's timing (monotonic, ns resolution)."""
        return time.monotonic()

    # -- lookups ----------------------------------------------------------------------------
    def room(self, token: str) -> TrialRoom | None:
        token = self.aliases.get(token, token)
        return self.rooms.get(token)

    def resolve(self, token: str) -> TrialRoom | ClosedTrial | None:
        """The room of ``token`` (following replacements), a closed trial's summary, or None."""
        room = self.room(token)
        if room is not None:
            return room
        if not isinstance(token, str) or not 8 <= len(token) <= 64:
            return None
        with self.sessions() as s:
            trial = s.scalar(select(Trial).where(Trial.token == token))
            hops = 0
            while trial is not None and trial.replaced_by_id is not None and hops < 16:
                trial = s.get(Trial, trial.replaced_by_id)
                hops += 1
            if trial is None:
                return None
            room = self.rooms.get(trial.token)
            if room is not None:
                return room
            outcome = s.scalar(select(OutcomeRow).where(OutcomeRow.trial_id == trial.id))
            return ClosedTrial(
                trial.id,
                trial.token,
                trial.status,
                trial.tick,
                trial.time,
                outcome.data if outcome is not None else None,
            )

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
                    code=secrets.token_urlsafe(12), kind=kind, external_id=external_id, data={}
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
        trial = await self.writer.run_sync(lambda: self._insert_trial(fields))
        return self._make_room(trial)

    async def create_demo_trial(self, *, seed: int, **kwargs: Any) -> TrialRoom | None:
        """Like :meth:`create_trial` for ``kind="demo"``; None when the demo cap is reached."""
        async with self._demo_lock:
            if self.demo_trials_live() >= self.live.demo_max_trials:
                return None
            return await self.create_trial(seed=seed, kind="demo", **kwargs)

    def _insert_trial(self, fields: dict[str, Any], *, replaces_id: int | None = None) -> Trial:
        with self.sessions.begin() as s:
            trial = Trial(
                token=new_token(),
                status=str(TrialStatus.PENDING),
                tick=0,
                time=0.0,
                paused_seconds=0.0,
                replaces_id=replaces_id,
                **fields,
            )
            s.add(trial)
            s.flush()
            now = utcnow()
            for robot, level in fields["autonomy"].items():
                s.add(
                    AutonomyChange(
                        trial_id=trial.id,
                        tick=0,
                        time=0.0,
                        robot=robot,
                        level=float(level),
                        repair=fields["repair"].get(robot, []),
                        source="initial",
                    )
                )
            s.add(
                TrialTransition(
                    trial_id=trial.id,
                    tick=0,
                    from_status=None,
                    to_status=str(TrialStatus.PENDING),
                    reason="created" if replaces_id is None else f"replaces trial {replaces_id}",
                    at=now,
                )
            )
            if replaces_id is not None:
                old = s.get(Trial, replaces_id)
                assert old is not None
                old.replaced_by_id = trial.id
        return trial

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

    def _make_room(self, trial: Trial) -> TrialRoom:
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
        if new is TrialStatus.RUNNING and not room.failed:
            if clock is None:
                clock = self.clocks[period] = TickClock(period, self)
                clock.start()
            clock.add(room)
        elif clock is not None:
            clock.remove(room)

    async def _sweep(self) -> None:
        interval = min(1.0, self.live.pause_limit / 4)
        while True:
            await asyncio.sleep(interval)
            now = self.loop_time()
            for token, room in list(self.rooms.items()):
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
                elif room.ended_at is not None and not room.connections:
                    if now - room.ended_at > self.live.ended_grace:
                        del self.rooms[token]
                elif room.failed and not room.connections:
                    del self.rooms[token]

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

    # -- recovery ------------------------------------------------------------------------------
    def recover(self) -> None:
        """Bring back the trials a previous server process left pending, running or paused."""
        with self.sessions() as s:
            trials = s.scalars(
                select(Trial)
                .where(Trial.status.in_([str(x) for x in LIVE_STATUSES]))
                .order_by(Trial.id)
            ).all()
        for trial in trials:
            try:
                self._recover_one(trial)
            except Exception:
                log.exception("trial %s could not be recovered", trial.id)

    def _recover_one(self, trial: Trial) -> None:
        status = TrialStatus(trial.status)
        if status is TrialStatus.PENDING:
            self._make_room(trial)
            return
        if self.live.restart_policy == "replace":
            self._replace(trial)
            return
        room = self._make_room(trial)
        problem = self._replay(room, trial.tick)
        ws = WriteSet()
        if problem:
            room.status = TrialStatus.RUNNING if status is TrialStatus.RUNNING else status
            room.transition(TrialStatus.INVALID, f"server restart: {problem}", ws)
        elif status is TrialStatus.RUNNING:
            room.transition(TrialStatus.PAUSED, "server restart", ws)
        else:
            ws.insert(
                TrialTransition,
                {
                    "trial_id": room.trial_id,
                    "tick": room.game.tick,
                    "from_status": str(status),
                    "to_status": str(status),
                    "reason": "server restart",
                    "at": utcnow(),
                },
            )
        from app.live.writer import write_sets

        write_sets(self.engine, [ws])
        log.info("trial %s resumed at tick %s (%s)", trial.id, room.game.tick, room.status)

    def _replace(self, trial: Trial) -> None:
        from app.live.writer import write_sets

        ws = WriteSet()
        ws.update(
            Trial,
            trial.id,
            status=str(TrialStatus.INTERRUPTED),
            status_reason="server restart",
            ended_at=utcnow(),
        )
        ws.insert(
            TrialTransition,
            {
                "trial_id": trial.id,
                "tick": trial.tick,
                "from_status": trial.status,
                "to_status": str(TrialStatus.INTERRUPTED),
                "reason": "server restart (policy replace)",
                "at": utcnow(),
            },
        )
        write_sets(self.engine, [ws])
        fields = {
            "seed": trial.seed,
            "settings": trial.settings,
            "autonomy": trial.autonomy,
            "repair": trial.repair,
            "session_id": trial.session_id,
            "kind": trial.kind,
            "label": trial.label,
            "controller": trial.controller,
            "controller_config": trial.controller_config,
        }
        new = self._insert_trial(fields, replaces_id=trial.id)
        self._make_room(new)
        self.aliases[trial.token] = new.token
        log.info("trial %s interrupted; replaced by trial %s", trial.id, new.id)

    def _replay(self, room: TrialRoom, until_tick: int) -> str | None:
        """Re-run ``room``'s trial from its logged inputs to ``until_tick``; a problem or None."""
        from app.game.inputs import parse_input

        with self.sessions() as s:
            rows = s.scalars(
                select(TrialInput)
                .where(TrialInput.trial_id == room.trial_id, TrialInput.tick <= until_tick)
                .order_by(TrialInput.tick, TrialInput.position)
            ).all()
            n_rel = s.scalar(
                select(func.count())
                .select_from(RelationalEventRow)
                .where(
                    RelationalEventRow.trial_id == room.trial_id,
                    RelationalEventRow.tick <= until_tick,
                )
            )
            n_game = s.scalar(
                select(func.count())
                .select_from(GameEventRow)
                .where(GameEventRow.trial_id == room.trial_id, GameEventRow.tick <= until_tick)
            )
        by_tick: dict[int, list[Any]] = defaultdict(list)
        for row in rows:
            if not (row.reason or "").startswith(p.NOT_APPLIED):  # those changed nothing
                by_tick[row.tick].append(parse_input(row.payload))
            if row.seq is not None:
                room.acks[row.seq] = p.AckMessage(
                    seq=row.seq, tick=row.tick, accepted=row.accepted, reason=row.reason
                )
                room.last_seq = max(room.last_seq, row.seq)
        room.applied = sorted(by_tick.items())
        ctx, game = room.ctx, room.game
        ctx.replaying = True
        ctx._drop_controls = until_tick > 0
        room.started = True
        room.controller.on_start(ctx)
        rel = gev = 0
        try:
            while game.tick < until_tick:
                ctx._drop_controls = game.tick + 1 < until_tick
                result = game.step(by_tick.get(game.tick + 1, []))
                rel += len(result.messages)
                gev += len(result.game_events)
                for m in result.messages:
                    if m.event.sender == "H" and m.event.type in ("inquire", "instruct"):
                        room.n_commands += 1
                room.controller.on_step(ctx, result)
                if result.outcome is not None:
                    return f"the replay reached the outcome at tick {result.tick}"
        finally:
            ctx.replaying = False
            ctx._drop_controls = False
        view = game.human_view()
        room.view = room.committed_view = view
        room.committed_tick, room.committed_time = game.tick, game.time
        room._last_checkpoint = game.tick
        if (rel, gev) != (n_rel, n_game):
            return (
                f"replay diverged from the log ({rel} relational and {gev} game events "
                f"replayed, {n_rel} and {n_game} logged)"
            )
        return None


def trial_summary(session: Session, trial: Trial) -> dict[str, Any]:
    """The JSON status of a trial (``GET /api/trials/{token}``), from committed rows."""

    def count(model: Any) -> int:
        return int(
            session.scalar(
                select(func.count()).select_from(model).where(model.trial_id == trial.id)
            )
            or 0
        )

    outcome = session.scalar(select(OutcomeRow).where(OutcomeRow.trial_id == trial.id))
    replaced_by = session.get(Trial, trial.replaced_by_id) if trial.replaced_by_id else None
    return {
        "token": trial.token,
        "status": trial.status,
        "status_reason": trial.status_reason,
        "kind": trial.kind,
        "seed": trial.seed,
        "autonomy": trial.autonomy,
        "tick": trial.tick,
        "time": trial.time,
        "n_inputs": count(TrialInput),
        "n_relational_events": count(RelationalEventRow),
        "n_game_events": count(GameEventRow),
        "outcome": outcome.data if outcome is not None else None,
        "replaced_by": replaced_by.token if replaced_by is not None else None,
    }


__all__ = ["DEFAULT_AUTONOMY", "ClosedTrial", "LiveManager", "TickClock", "trial_summary"]
