"""The tick clock: steps every running room of one tick period at its instants.

One clock steps all rooms that share a period at the same instants: every tick it steps each
running room in turn (inputs queued since the last tick are applied now), collects all their rows
into one write set, and hands it to the writer, which commits it in one transaction in its thread
and only then sends the acks and tick messages. The clock does not wait for the commit: stepping
and writing overlap, and if writes fall behind, the writer commits several ticks at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import heapq
import logging
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

from app.data.models import TrialStatus
from app.live.metrics import LiveMetrics
from app.live.storage.writer import WriteSet

if TYPE_CHECKING:
    from app.live.rooms.room import TrialRoom

log = logging.getLogger(__name__)


class Clock(Protocol):
    """Where the live server reads time (seconds, monotonic) and waits."""

    def now(self) -> float: ...

    def sleep(self, delay: float) -> Awaitable[None]: ...


@dataclass(frozen=True, slots=True)
class WallClock:
    """Where the live server reads time and waits: monotonic seconds and ``asyncio.sleep``.

    Injected into the manager, its clocks and rooms, so a test can substitute its own.
    ``time.monotonic`` rather than ``loop.time()``: uvloop's is cached per iteration, in ms.
    """

    now: Callable[[], float] = time.monotonic
    sleep: Callable[[float], Awaitable[None]] = field(default=asyncio.sleep)


class ManualClock:
    """A clock that moves only when told (:meth:`advance`): ticks, pause limits and idle
    timeouts happen at exact, reproducible instants, and a test waits for them by advancing
    time instead of sleeping. Use it on one event loop."""

    def __init__(self, start: float = 0.0) -> None:
        self._now = float(start)
        self._waiters: list[tuple[float, int, asyncio.Future[None]]] = []
        self._order = 0

    def now(self) -> float:
        return self._now

    async def sleep(self, delay: float) -> None:
        future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._order += 1
        heapq.heappush(self._waiters, (self._now + max(0.0, delay), self._order, future))
        await future

    async def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds``, waking every sleeper whose time comes, in order,
        and letting it run (and sleep again) before time moves on."""
        target = self._now + seconds
        while self._waiters and self._waiters[0][0] <= target:
            deadline, _, future = heapq.heappop(self._waiters)
            self._now = max(self._now, deadline)
            if not future.done():
                future.set_result(None)
            for _ in range(3):  # the woken task runs up to its next sleep
                await asyncio.sleep(0)
        self._now = target


class TickClock:
    """Steps its rooms every ``period`` wall seconds.

    The period is cut into ``phases`` slots (about 10 ms each at 10 Hz); a room joins the
    least-loaded slot when it starts running, and the rooms of one slot are stepped together at
    the slot's instant, their rows committed in one transaction. Spreading rooms over the period
    keeps each room's tick close to its own schedule however many rooms there are (stepping 500
    rooms at one instant would make the last one tens of ms late every tick).
    """

    MIN_SLOT = 0.005  # s

    def __init__(
        self,
        period: float,
        *,
        metrics: LiveMetrics,
        submit: Callable[[WriteSet], None],
        clock: Clock | None = None,
        phases: int | None = None,
    ) -> None:
        self.period = period
        self.metrics = metrics
        self.submit = submit
        self.clock: Clock = clock or WallClock()
        if phases is None:
            phases = max(1, min(10, int(period / self.MIN_SLOT)))
        self.phases = phases
        self.slots: list[dict[int, TrialRoom]] = [{} for _ in range(phases)]
        self._slot_of: dict[int, int] = {}
        self._next = 0  # the slot stepped at the next instant
        #: rooms to step at the next instant, out of their own slot
        self._early: dict[int, TrialRoom] = {}
        #: rooms that took their own slot's next tick early: that slot passes them over once
        self._ahead: set[int] = set()
        #: rooms ahead with an input waiting: their own slot steps them early again
        self._deferred: set[int] = set()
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
        self._early.pop(room.trial_id, None)
        self._ahead.discard(room.trial_id)
        self._deferred.discard(room.trial_id)

    def expedite(self, room: TrialRoom) -> None:
        """Step ``room`` at the next instant rather than at its own slot's (an input waits).

        Not when its own slot is next anyway. A room ahead already (its next tick was taken
        early) is stepped at its own slot's instant, its next tick early again."""
        rid = room.trial_id
        i = self._slot_of.get(rid)
        if i is None:
            return
        if rid in self._ahead:
            self._deferred.add(rid)
        elif i != self._next:
            self._early[rid] = room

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
        now, sleep = self.clock.now, self.clock.sleep
        metrics = self.metrics
        step = self.period / self.phases
        ahead, deferred = self._ahead, self._deferred
        scheduled = now()
        i = 0
        while True:
            self._next = i
            delay = scheduled - now()
            if delay > 0:
                await sleep(delay)
            rooms = self.slots[i]
            early, self._early = self._early, {}
            if rooms or early:
                start = now()
                batch = WriteSet()
                lateness = metrics.tick_lateness
                t = start
                for rid, room in list(rooms.items()):
                    if room.status is not TrialStatus.RUNNING or room.failed:
                        continue
                    if rid not in ahead:
                        lateness.add(t - scheduled)
                    elif rid in deferred:  # an input waits: its next tick early, again
                        deferred.discard(rid)
                        metrics.early_ticks += 1
                    else:  # its tick of this instant ran early
                        ahead.discard(rid)
                        continue
                    t = self._step(room, batch, t)
                for rid, room in early.items():
                    if rid in rooms or rid in ahead or rid not in self._slot_of:
                        continue  # moved to this slot, stepped already, or gone
                    if room.status is not TrialStatus.RUNNING or room.failed:
                        continue
                    ahead.add(rid)
                    metrics.early_ticks += 1
                    t = self._step(room, batch, t)
                if batch:
                    self.submit(batch)
                metrics.step_seconds.add(now() - start)
            i = (i + 1) % self.phases
            scheduled += step
            behind = now() - scheduled
            if behind > self.period:  # more than a whole period behind: give missed ticks up
                skipped = int(behind // step)
                metrics.skipped_ticks += skipped
                for k in range(min(skipped, self.phases)):  # a slot given up passes them over
                    given_up = self.slots[(i + k) % self.phases].keys()
                    ahead.difference_update(given_up)
                    deferred.difference_update(given_up)
                scheduled += skipped * step
                i = (i + skipped) % self.phases

    def _step(self, room: TrialRoom, batch: WriteSet, t: float) -> float:
        """Step ``room`` into ``batch`` at ``t``; when it finished."""
        try:
            room.step(batch, t)
        except Exception as exc:
            log.exception("trial %s: step failed", room.trial_id)
            room.fail(exc)
        done = self.clock.now()
        self.metrics.room_step.add(done - t)
        return done


__all__ = ["Clock", "ManualClock", "TickClock", "WallClock"]
