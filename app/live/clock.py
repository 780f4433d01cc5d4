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
from app.live.writer import WriteSet

if TYPE_CHECKING:
    from app.live.room import TrialRoom

log = logging.getLogger(__name__)


class Clock(Protocol):
    """Where the live server reads time (seconds, monotonic) and waits."""

    def now(self) -> float: ...

    async def sleep(self, delay: float) -> None: ...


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
        now, sleep = self.clock.now, self.clock.sleep
        metrics = self.metrics
        step = self.period / self.phases
        scheduled = now()
        i = 0
        while True:
            delay = scheduled - now()
            if delay > 0:
                await sleep(delay)
            rooms = self.slots[i]
            if rooms:
                start = now()
                batch = WriteSet()
                lateness, room_step = metrics.tick_lateness, metrics.room_step
                t = start
                for room in list(rooms.values()):
                    if room.status is not TrialStatus.RUNNING or room.failed:
                        continue
                    lateness.add(t - scheduled)
                    try:
                        room.step(batch, t)
                    except Exception as exc:
                        log.exception("trial %s: step failed", room.trial_id)
                        room.fail(exc)
                    done = now()
                    room_step.add(done - t)
                    t = done
                if batch:
                    self.submit(batch)
                metrics.step_seconds.add(now() - start)
            i = (i + 1) % self.phases
            scheduled += step
            behind = now() - scheduled
            if behind > self.period:  # more than a whole period behind: give missed ticks up
                skipped = int(behind // step)
                metrics.skipped_ticks += skipped
                scheduled += skipped * step
                i = (i + skipped) % self.phases


__all__ = ["Clock", "ManualClock", "TickClock", "WallClock"]
