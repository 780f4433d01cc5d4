"""The event loop's own care: its saturation measured, the cyclic garbage collector kept out of
the ticks. :class:`LoopCare` is one of the parts :class:`~app.live.manager.LiveManager` is
composed of; it sees of the manager only what :class:`LoopCareHost` names."""

from __future__ import annotations

import asyncio
import gc
import logging
import time
from collections.abc import Iterable
from typing import TYPE_CHECKING, Protocol

from app.data.models import TrialStatus
from app.live.metrics import LiveMetrics
from app.live.settings import LiveSettings

if TYPE_CHECKING:
    from app.live.rooms.room import TrialRoom

log = logging.getLogger(__name__)


class LoopCareHost(Protocol):
    """What the loop's care needs of the live manager."""

    @property
    def metrics(self) -> LiveMetrics: ...

    @property
    def live(self) -> LiveSettings: ...

    @property
    def rooms(self) -> dict[str, TrialRoom]: ...


class LoopCare:
    """The loop's background care: a saturation monitor and the garbage collector's schedule."""

    def __init__(self, host: LoopCareHost) -> None:
        self.host = host

    async def watch(self, interval: float = 0.05) -> None:
        """The event loop's saturation: every ``interval`` s, how late a timer fired (lag) and
        the share of the window its thread was on the CPU (busy; near 1 = saturated)."""
        metrics = self.host.metrics
        wall, cpu = time.monotonic(), time.thread_time()
        while True:
            await asyncio.sleep(interval)
            now, used = time.monotonic(), time.thread_time()
            metrics.loop_lag.add(max(0.0, now - wall - interval))
            metrics.loop_busy.add(min(1.0, (used - cpu) / max(now - wall, 1e-9)))
            wall, cpu = now, used

    async def collect(self) -> None:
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
            await asyncio.sleep(self.host.live.gc_freeze_interval)
            if _any_running(self.host.rooms.values()):
                gc.freeze()
            else:
                gc.unfreeze()
                gc.collect()
                gc.freeze()


def _any_running(rooms: Iterable[TrialRoom]) -> bool:
    return any(r.status is TrialStatus.RUNNING for r in rooms)
