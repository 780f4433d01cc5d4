"""Prometheus metrics of the live server (``prometheus_client``), for a lab's monitoring.

Read at scrape time from what the server already counts (``app.live.metrics.LiveMetrics``), so
serving them costs nothing between scrapes:

- ``sartrust_ticks_total``, ``sartrust_skipped_ticks_total``, ``sartrust_early_ticks_total``:
  room-ticks stepped, clock ticks given up, room-ticks run early for an input;
- ``sartrust_tick_lateness_seconds``: a histogram of how late each room's step began;
- ``sartrust_ack_latency_seconds``: a histogram of input to acknowledgement (its ``_count`` is
  the acks sent);
- ``sartrust_commit_seconds``: a histogram of the writer's transactions, begin to synced (its
  ``_count`` is the commits); ``sartrust_commit_rows_total``;
- ``sartrust_event_loop_lag_seconds``: how late a 50 ms timer on the event loop fires;
- ``sartrust_live_trials{status}``: the trials this process hosts, by status;
- ``sartrust_participants{study,status}``: study participants by status (a database count);
- ``sartrust_errors_total{logger}``: log records at ERROR or above, by logger;
- ``sartrust_info{version,hosting,worker}`` and the process collector's CPU and memory.

They are served on ``/metrics`` of the server's own port behind a bearer token
(``SARTRUST_PROMETHEUS__TOKEN``), or on an address of their own without one
(``SARTRUST_PROMETHEUS__LISTEN=127.0.0.1:9464``; with ``--workers N`` worker *k* listens on
port + *k*); with neither set, ``/metrics`` answers 404. With ``--workers N`` and a token,
``/metrics`` on any worker adds up the metrics of every worker (:func:`merge`; each worker's
own are ``/metrics?scope=worker``).
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Iterator
from typing import Any

from prometheus_client import CollectorRegistry, ProcessCollector, generate_latest
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
    Metric,
)
from prometheus_client.registry import Collector

from app import __version__
from app.live.metrics import HISTOGRAM_EDGES_MS, Series

log = logging.getLogger(__name__)

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"


class ErrorCounter(logging.Handler):
    """Counts log records at ERROR and above, by logger name."""

    def __init__(self) -> None:
        super().__init__(level=logging.ERROR)
        self.counts: Counter[str] = Counter()

    def emit(self, record: logging.LogRecord) -> None:
        self.counts[record.name] += 1


def _histogram(name: str, doc: str, series: Series) -> HistogramMetricFamily:
    buckets: list[tuple[str, float]] = []
    running = 0
    for edge_ms, n in zip(HISTOGRAM_EDGES_MS, series.buckets, strict=False):
        running += n
        buckets.append((repr(edge_ms / 1000.0), running))
    buckets.append(("+Inf", series.count))
    return HistogramMetricFamily(name, doc, buckets=buckets, sum_value=series.total)


class LiveCollector(Collector):
    """The live server's metrics, read when Prometheus scrapes (in any thread)."""

    def __init__(
        self,
        manager: Any,
        errors: ErrorCounter,
        participants: Callable[[], list[tuple[str, str, int]]],
        info: dict[str, str],
    ) -> None:
        self.manager, self.errors, self.participants, self.info = (
            manager,
            errors,
            participants,
            info,
        )

    def collect(self) -> Iterator[Metric]:
        m = self.manager.metrics
        info = GaugeMetricFamily(
            "sartrust_info", "the server's version and hosting", labels=list(self.info)
        )
        info.add_metric(list(self.info.values()), 1)
        yield info
        yield CounterMetricFamily("sartrust_ticks", "room-ticks stepped", value=m.room_step.count)
        yield CounterMetricFamily(
            "sartrust_skipped_ticks", "clock ticks given up (the clock fell a period behind)",
            value=m.skipped_ticks,
        )  # fmt: skip
        yield CounterMetricFamily(
            "sartrust_early_ticks", "room-ticks run early for a participant's input",
            value=m.early_ticks,
        )  # fmt: skip
        yield _histogram(
            "sartrust_tick_lateness_seconds",
            "per room-tick: when its step began minus the tick's scheduled start",
            m.tick_lateness,
        )
        yield _histogram(
            "sartrust_ack_latency_seconds",
            "per acknowledged input: ack written to the socket minus the start of its tick",
            m.ack_latency,
        )
        yield _histogram(
            "sartrust_commit_seconds",
            "per database transaction of the writer: begin to synced",
            m.write_seconds,
        )
        yield CounterMetricFamily(
            "sartrust_commit_rows", "rows inserted or updated by the writer's transactions",
            value=float(sum(m.rows_per_commit.samples)),
        )  # fmt: skip
        yield _histogram(
            "sartrust_event_loop_lag_seconds", "how late a 50 ms timer on the event loop fired",
            m.loop_lag,
        )  # fmt: skip
        live = GaugeMetricFamily(
            "sartrust_live_trials", "trials hosted by this process, by status", labels=["status"]
        )
        by_status = Counter(str(r.status) for r in list(self.manager.rooms.values()))
        for status in sorted({"pending", "running", "paused", *by_status}):
            live.add_metric([status], by_status[status])
        yield live
        people = GaugeMetricFamily(
            "sartrust_participants", "study participants by study and status",
            labels=["study", "status"],
        )  # fmt: skip
        try:
            for study, status, n in self.participants():
                people.add_metric([study, status], n)
        except Exception:  # a scrape must answer even when the database does not
            log.warning("metrics: participants could not be counted", exc_info=True)
        yield people
        errors = CounterMetricFamily(
            "sartrust_errors", "log records at ERROR or above, by logger", labels=["logger"]
        )
        for name, n in sorted(self.errors.counts.items()):
            errors.add_metric([name], n)
        yield errors


class Metrics:
    """One app's registry and collector; :meth:`render` is the exposition text."""

    def __init__(self, manager: Any, info: dict[str, str]) -> None:
        from app.data.repositories.study_records import participant_counts_everywhere

        def participants() -> list[tuple[str, str, int]]:
            with manager.sessions() as s:
                return [(r.study, r.status, r.n) for r in participant_counts_everywhere(s)]

        self.errors = ErrorCounter()
        self.registry = CollectorRegistry(auto_describe=False)
        self.registry.register(
            LiveCollector(manager, self.errors, participants, {"version": __version__, **info})
        )
        self.registry.register(ProcessCollector(registry=None))
        self._server: Any = None

    def install(self) -> None:
        # the root logger gets the application's records; uvicorn's own do not propagate to it
        for name in ("", "uvicorn"):
            logging.getLogger(name).addHandler(self.errors)

    def render(self) -> bytes:
        return generate_latest(self.registry)

    def listen(self, host: str, port: int) -> None:
        """Serve the metrics on ``host:port`` (prometheus_client's own threaded server)."""
        from prometheus_client import start_http_server

        self._server, _thread = start_http_server(port, addr=host, registry=self.registry)

    def stop(self) -> None:
        for name in ("", "uvicorn"):
            logging.getLogger(name).removeHandler(self.errors)
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None


#: families added up over the workers of one server (counters, histograms, hosted trials)
SUMMED = frozenset({
    "sartrust_ticks", "sartrust_skipped_ticks", "sartrust_early_ticks",
    "sartrust_tick_lateness_seconds", "sartrust_ack_latency_seconds", "sartrust_commit_seconds",
    "sartrust_commit_rows", "sartrust_event_loop_lag_seconds", "sartrust_live_trials",
    "sartrust_errors",
})  # fmt: skip
#: families every worker reads from the one database: this worker's answer is the answer
SHARED = frozenset({"sartrust_participants"})


def merge(own: str, peers: dict[str, str | None]) -> bytes:
    """One exposition for several workers: this worker's text and each peer's (``None``: the
    peer did not answer), by base URL.

    The counters, histograms and hosted trials of :data:`SUMMED` are added up sample by sample
    (same name and labels); ``sartrust_participants`` (a database count) is this worker's;
    ``sartrust_info`` has one sample per worker (its ``worker`` label); every other family (the
    process collector's CPU, memory, files) gets a ``worker`` label. ``sartrust_workers{state}``
    counts the workers that answered (``up``, this one included) and those that did not.
    """
    from prometheus_client.metrics_core import Metric as Family
    from prometheus_client.parser import text_string_to_metric_families

    texts = [own, *(t for t in peers.values() if t is not None)]
    families: dict[str, Family] = {}
    sums: dict[str, dict[tuple[str, tuple], float]] = {}
    for k, text in enumerate(texts):
        parsed = list(text_string_to_metric_families(text))
        worker = next(
            (s.labels.get("worker", "") for f in parsed if f.name == "sartrust_info"
             for s in f.samples), str(k),
        )  # fmt: skip
        for f in parsed:
            out = families.get(f.name)
            if out is None:
                out = families[f.name] = Family(f.name, f.documentation, f.type, f.unit)
            if f.name in SUMMED:
                acc = sums.setdefault(f.name, {})
                for smp in f.samples:
                    key = (smp.name, tuple(sorted(smp.labels.items())))
                    acc[key] = acc.get(key, 0.0) + smp.value
            elif f.name in SHARED:
                if k == 0:
                    out.samples.extend(f.samples)
            elif f.name == "sartrust_info":
                out.samples.extend(f.samples)
            else:
                for smp in f.samples:
                    out.add_sample(smp.name, {**smp.labels, "worker": worker}, smp.value)
    for name, acc in sums.items():
        for (sample, labels), value in acc.items():
            families[name].add_sample(sample, dict(labels), value)
    up = Family("sartrust_workers", "workers of this server whose metrics are here", "gauge")
    down = sum(t is None for t in peers.values())
    up.add_sample("sartrust_workers", {"state": "up"}, float(len(texts)))
    up.add_sample("sartrust_workers", {"state": "down"}, float(down))
    families["sartrust_workers"] = up

    class _Fixed(Collector):
        def collect(self) -> Iterator[Metric]:
            yield from families.values()

    registry = CollectorRegistry(auto_describe=False)
    registry.register(_Fixed())
    return generate_latest(registry)


__all__ = ["CONTENT_TYPE", "ErrorCounter", "LiveCollector", "Metrics", "merge"]
