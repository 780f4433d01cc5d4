"""In-process timing series of the live server (bounded memory), read by ``/api/metrics``."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

MAX_SAMPLES = 500_000


@dataclass
class Series:
    """The most recent samples of one quantity, in seconds."""

    samples: deque[float] = field(default_factory=lambda: deque(maxlen=MAX_SAMPLES))
    count: int = 0

    def add(self, value: float) -> None:
        self.samples.append(value)
        self.count += 1

    def summary(self) -> dict[str, float | int | None]:
        if not self.samples:
            return {"n": 0, "p50_ms": None, "p99_ms": None, "max_ms": None, "mean_ms": None}
        a = np.fromiter(self.samples, dtype=float, count=len(self.samples)) * 1000.0
        p50, p99 = np.percentile(a, [50, 99])
        return {
            "n": int(a.size),
            "p50_ms": round(float(p50), 3),
            "p99_ms": round(float(p99), 3),
            "max_ms": round(float(a.max()), 3),
            "mean_ms": round(float(a.mean()), 3),
        }


@dataclass
class LiveMetrics:
    #: per room and tick: when its step began minus the tick's scheduled start
    tick_lateness: Series = field(default_factory=Series)
    #: per acknowledged input: when the ack went to the socket minus the start of its tick
    ack_latency: Series = field(default_factory=Series)
    #: per clock tick: wall time to step every due room (engine, view, patch, JSON)
    step_seconds: Series = field(default_factory=Series)
    #: per transaction: wall time of the database write (in the writer thread)
    write_seconds: Series = field(default_factory=Series)
    #: per transaction: how many tick batches it committed together
    batches_per_commit: Series = field(default_factory=Series)
    #: clock ticks given up because the clock fell more than a period behind
    skipped_ticks: int = 0

    def reset(self) -> None:
        fresh = LiveMetrics()
        self.__dict__.update(fresh.__dict__)

    def summary(self) -> dict:
        return {
            "tick_lateness": self.tick_lateness.summary(),
            "ack_latency": self.ack_latency.summary(),
            "step_seconds": self.step_seconds.summary(),
            "write_seconds": self.write_seconds.summary(),
            "batches_per_commit": {
                "n": self.batches_per_commit.count,
                "mean": (
                    round(float(np.mean(self.batches_per_commit.samples)), 3)
                    if self.batches_per_commit.samples
                    else None
                ),
            },
            "skipped_ticks": self.skipped_ticks,
        }


__all__ = ["LiveMetrics", "Series"]
