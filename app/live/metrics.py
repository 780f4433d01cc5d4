"""In-process timing series of the live server (bounded memory), read by ``/api/metrics``.

One :class:`Series` per stage an input goes through, so a tail can be traced to its stage
instead of guessed at: the wait for the tick, staging in the room (``room_step``), hand-off to the writer, waiting for
the transaction, the statements, the sync, the reply back to the event loop, and the ack's send
on its socket; plus SQLite's WAL checkpoints and the event loop's own lag and busy share.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass, field

import numpy as np

MAX_SAMPLES = 500_000

#: upper edges (ms) of the histogram buckets every series reports; the last bucket is open
HISTOGRAM_EDGES_MS: tuple[float, ...] = (0.1, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000)


@dataclass
class Series:
    """The most recent samples of one quantity, in seconds, and a histogram of all of them."""

    samples: deque[float] = field(default_factory=lambda: deque(maxlen=MAX_SAMPLES))
    count: int = 0
    #: the sum of every sample (s): a Prometheus histogram's ``_sum``
    total: float = 0.0
    buckets: list[int] = field(default_factory=lambda: [0] * (len(HISTOGRAM_EDGES_MS) + 1))

    def add(self, value: float) -> None:
        self.samples.append(value)
        self.count += 1
        self.total += value
        self.buckets[bisect.bisect_left(HISTOGRAM_EDGES_MS, value * 1000.0)] += 1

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

    def histogram(self) -> dict[str, list]:
        """Counts per bucket: ``counts[i]`` samples <= ``le_ms[i]`` (and above the previous)."""
        return {"le_ms": [*HISTOGRAM_EDGES_MS, None], "counts": list(self.buckets)}


@dataclass
class Counts:
    """Plain numbers (rows, pages, shares): their mean, p99 and max, no unit conversion."""

    samples: deque[float] = field(default_factory=lambda: deque(maxlen=MAX_SAMPLES))

    def add(self, value: float) -> None:
        self.samples.append(value)

    def summary(self) -> dict[str, float | int | None]:
        if not self.samples:
            return {"n": 0, "mean": None, "p99": None, "max": None}
        a = np.fromiter(self.samples, dtype=float, count=len(self.samples))
        return {
            "n": int(a.size),
            "mean": round(float(a.mean()), 3),
            "p99": round(float(np.percentile(a, 99)), 3),
            "max": round(float(a.max()), 3),
        }


#: the stages of an input's way to its ack, in order (see docs/server.md)
STAGES = (
    "input_wait",
    "room_step",
    "handoff",
    "wait",
    "commit",
    "sync",
    "reply",
    "ack_send",
)


@dataclass
class LiveMetrics:
    #: per room and tick: when its step began minus the tick's scheduled start
    tick_lateness: Series = field(default_factory=Series)
    #: per acknowledged input: when the ack went to the socket minus the start of its tick
    ack_latency: Series = field(default_factory=Series)
    #: per clock slot: wall time to step every due room (engine, view, patch, JSON)
    step_seconds: Series = field(default_factory=Series)
    #: per transaction: begin to synced (statements + COMMIT), in the writer
    write_seconds: Series = field(default_factory=Series)
    #: per transaction: how many write sets (clock slots, status changes) it committed together
    batches_per_commit: Counts = field(default_factory=Counts)
    #: per transaction: rows inserted or updated
    rows_per_commit: Counts = field(default_factory=Counts)
    # -- the stages, per room-tick or per write set ---------------------------------------
    #: per participant input: queued by the room -> the start of the tick that applies it
    input_wait: Series = field(default_factory=Series)
    #: per room-tick: ``room.step`` (inputs applied, rows staged, view patch, tick message)
    room_step: Series = field(default_factory=Series)
    #: per write set: submitted on the loop -> received by the writer (pickling, pipe)
    handoff: Series = field(default_factory=Series)
    #: per write set: received by the writer -> its transaction begins (the previous syncs)
    wait: Series = field(default_factory=Series)
    #: per transaction: the statements (begin -> before COMMIT)
    commit: Series = field(default_factory=Series)
    #: per transaction: COMMIT (the sync; with ``disk_sync_delay``, the emulated extra too)
    sync: Series = field(default_factory=Series)
    #: per write set: synced -> its callbacks run on the loop (reply pipe, loop wake-up)
    reply: Series = field(default_factory=Series)
    #: per ack: queued to the connection's outbox -> written to its socket
    ack_send: Series = field(default_factory=Series)
    #: per WAL checkpoint (SQLite, in the writer process's checkpoint thread)
    checkpoint: Series = field(default_factory=Series)
    #: per WAL checkpoint: pages copied into the database
    checkpoint_pages: Counts = field(default_factory=Counts)
    #: every ~50 ms: how late a timer on the event loop fired (its saturation, as felt)
    loop_lag: Series = field(default_factory=Series)
    #: every ~50 ms: share (0-1) of that window the loop's thread spent on the CPU
    loop_busy: Counts = field(default_factory=Counts)
    #: clock ticks given up because the clock fell more than a period behind
    skipped_ticks: int = 0
    #: room-ticks run early, at the next slot, for a participant's input (``early_input_ticks``)
    early_ticks: int = 0
    #: messages written at once whose write suspended (the client's socket full): finished by
    #: a task of their own, the messages after them queued
    suspended_writes: int = 0

    def reset(self) -> None:
        fresh = LiveMetrics()
        self.__dict__.update(fresh.__dict__)

    def summary(self) -> dict:
        return {
            "tick_lateness": self.tick_lateness.summary(),
            "ack_latency": self.ack_latency.summary(),
            "step_seconds": self.step_seconds.summary(),
            "write_seconds": self.write_seconds.summary(),
            "batches_per_commit": self.batches_per_commit.summary(),
            "rows_per_commit": self.rows_per_commit.summary(),
            "commits": self.write_seconds.count,
            "stages": {name: getattr(self, name).summary() for name in STAGES},
            "histograms": {
                name: getattr(self, name).histogram()
                for name in ("tick_lateness", "ack_latency", *STAGES, "checkpoint", "loop_lag")
            },
            "checkpoint": self.checkpoint.summary(),
            "checkpoint_pages": self.checkpoint_pages.summary(),
            "loop_lag": self.loop_lag.summary(),
            "loop_busy": self.loop_busy.summary(),
            "skipped_ticks": self.skipped_ticks,
            "early_ticks": self.early_ticks,
            "suspended_writes": self.suspended_writes,
        }


__all__ = ["HISTOGRAM_EDGES_MS", "STAGES", "Counts", "LiveMetrics", "Series"]
