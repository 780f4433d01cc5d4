"""The event loop's own care: its saturation measured, the cyclic garbage collector kept out of
the ticks."""

from __future__ import annotations

import asyncio
import gc
import logging
import time
from typing import TypeVar

from app.data.models import TrialStatus

T = TypeVar("T")

log = logging.getLogger(__name__)


class LoopCare:
    """Background tasks of :class:`~app.live.manager.LiveManager` (mixed into it)."""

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
