"""The one database writer of the live server: group commit, in a child process by default.

Everything the live server writes goes through :class:`Writer`: a :class:`WriteSet` holds rows to
insert, rows to update by id, and callbacks to run on the event loop once the transaction has
committed (this is where acknowledgements are sent). Write sets are shipped to the committing
side as they come; it takes every one that is waiting into ONE transaction, and whatever
arrives while that transaction syncs joins the next. So the commit rate adapts to the disk: with
slow syncs there are fewer, larger commits, and no backlog forms behind them. Callbacks run in
submission order, each only after its rows (and everything submitted before them) are synced.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Engine

from app.live.metrics import LiveMetrics
from app.live.storage.committer import (
    _RESUME_MARK,
    REFUSED,
    RESUME,
    WRITER_GONE,
    Committer,
    CommitTimes,
    LeaseLost,
    WriterProcessError,
    _segments,
    _writer_process,
    is_lease_lost,
    is_transient,
)
from app.live.storage.process_link import _ProcessLink
from app.live.storage.write_sets import TABLE_ORDER, WriteSet, to_payload, write_payload, write_sets

log = logging.getLogger(__name__)


@dataclass(slots=True)
class _Entry:
    """A submitted write set, until its transaction is known committed or failed."""

    id: int
    ws: WriteSet
    submitted: float
    has_rows: bool


class Writer:
    """Serialises all live writes with group commit, in a child process or a thread.

    :meth:`submit` returns at once; write sets are committed in submission order, and each
    one's callbacks run on the event loop after its transaction committed (``on_commit``) or
    failed (``on_error``). ``mode="process"`` (the server's default) runs the SQL in a child
    process: the loop writes each write set to its socket as it is submitted and reads the
    answers with its selector, so the database work runs on another core, never holds the
    loop's GIL, and neither the loop nor a slow sync ever waits for the other.
    ``mode="thread"`` does the same in a thread of this process. Either way the committing
    side takes everything that waits into one transaction (group commit).

    ``sync_delay`` (bench only: ``SARTRUST_LIVE__DISK_SYNC_DELAY``) emulates a slower disk;
    ``checkpoint_interval`` moves SQLite's WAL checkpoints into a thread of the writer process;
    ``commit_interval`` (s) is the least time between the starts of two commits (what arrives
    meanwhile joins the next one; 0: as soon as something waits).
    """

    def __init__(
        self,
        engine: Engine,
        metrics: LiveMetrics | None = None,
        *,
        mode: str = "thread",
        sqlite_synchronous: str = "FULL",
        sync_delay: float = 0.0,
        checkpoint_interval: float | None = 0.5,
        lease_holder: str | None = None,
        commit_interval: float = 0.0,
    ) -> None:
        if mode not in ("thread", "process"):
            raise ValueError(f"writer mode must be 'thread' or 'process', not {mode!r}")
        self.engine = engine
        self.metrics = metrics or LiveMetrics()
        self.mode = mode
        self.sqlite_synchronous = sqlite_synchronous
        self.sync_delay = sync_delay
        self.checkpoint_interval = checkpoint_interval
        #: shared hosting: every commit checks that this worker holds its trials' leases
        self.lease_holder = lease_holder
        self.commit_interval = commit_interval
        self._proc: Any = None
        self._link: _ProcessLink | None = None
        #: run_sync's thread (ORM writes of the study, trial creation)
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sartrust-db")
        self._loop: asyncio.AbstractEventLoop | None = None
        #: thread mode: write sets for the committing thread
        self._outbox: queue.SimpleQueue[tuple[int, WriteSet] | None] = queue.SimpleQueue()
        self._inflight: deque[_Entry] = deque()
        self._waiters: list[tuple[int, asyncio.Future[None]]] = []
        self._next_id = 1
        self._done_id = 0  # every write set up to this id has had its callbacks run
        self._threads: list[threading.Thread] = []
        self._stopping = False
        self._drain_scheduled = False
        #: the error of the commit whose ``on_error`` callbacks are running now, else None (so
        #: a callback can tell a refused commit from other failures)
        self.failing_commit: Exception | None = None

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        if self.mode == "process":
            self._spawn()
            return
        self._committer = Committer(
            self.engine, sync_delay=self.sync_delay, lease_holder=self.lease_holder
        )
        thread = threading.Thread(target=self._commit_loop, name="sartrust-db-commit", daemon=True)
        thread.start()
        self._threads.append(thread)

    async def stop(self) -> None:
        await self.flush()
        self._stopping = True
        loop = asyncio.get_running_loop()
        if self.mode == "thread":
            self._outbox.put(None)
            for thread in self._threads:
                await loop.run_in_executor(None, thread.join, 15)
            self._threads = []
            self._committer.close()
        elif self._link is not None:
            link, proc = self._link, self._proc
            link.send(None)  # the writer process ends after what it has: then its EOF
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(link.closed.wait(), 15)
            link.close()
            await loop.run_in_executor(None, proc.join, 10)
            if proc.is_alive():
                proc.kill()
                await loop.run_in_executor(None, proc.join, 5)
            self._proc = self._link = None
        self._executor.shutdown(wait=True)

    def _spawn(self) -> None:
        """Start a writer process, linked to this event loop by a socket pair: write sets are
        written to it from the loop, answers read by the loop (no thread, no GIL hand-off)."""
        import multiprocessing
        import socket

        assert self._loop is not None
        ctx = multiprocessing.get_context("spawn")
        ours, child = ctx.Pipe()  # duplex: a socket pair
        url = self.engine.url.render_as_string(hide_password=False)
        self._proc = ctx.Process(
            target=_writer_process,
            args=(
                url,
                self.sqlite_synchronous,
                child,
                self.sync_delay,
                self.checkpoint_interval,
                self._link is not None,  # a respawned process refuses until the resume word
                self.lease_holder,
                self.commit_interval,
            ),
            name="sartrust-writer",
            daemon=True,
        )
        self._proc.start()
        child.close()
        sock = socket.socket(fileno=os.dup(ours.fileno()))
        ours.close()
        sock.setblocking(False)
        self._link = _ProcessLink(self, sock, self._loop)

    def _link_lost(self, link: _ProcessLink, exc: BaseException | None) -> None:
        """The writer process is gone: what it had not answered fails; a new one takes over."""
        if link is not self._link or self._stopping:
            return
        # whether its transaction committed is unknown: its rooms stop (on_error)
        log.error("the writer process is gone (%s); starting a new one", exc)
        proc = self._proc
        with contextlib.suppress(Exception):
            proc.join(0.5)
        lost = link.last_sent
        self._spawn()
        error = f"{WRITER_GONE} ({exc or 'connection closed'})"
        self._completed(lost, error, [], None)

    def _take(self, due: float) -> list[tuple[int, WriteSet]] | None:
        """Block for the next write set, then take every other one waiting, and those that
        arrive until ``due`` (``time.monotonic()``) (None: stop)."""
        first = self._outbox.get()
        if first is None:
            return None
        taken = [first]
        while True:
            wait = due - time.monotonic()
            try:
                item = self._outbox.get(timeout=wait) if wait > 0 else self._outbox.get_nowait()
            except queue.Empty:
                return taken
            if item is None:
                self._outbox.put(None)  # after these
                return taken
            taken.append(item)

    def _commit_loop(self) -> None:
        """Thread mode: group commit in this thread."""
        refusing = False  # after a failed commit, until the resume mark (as the process)
        last_begun = -self.commit_interval
        while True:
            taken = self._take(last_begun + self.commit_interval)
            if taken is None:
                return
            last_begun = time.monotonic()
            for segment in _segments(taken):
                if segment is None:
                    refusing = False
                    continue
                received = [(segment[-1][0], time.monotonic())]
                if refusing:
                    self._call(segment[-1][0], REFUSED, received, None)
                    continue
                payload = to_payload([ws for _, ws in segment])
                try:
                    times = self._committer.commit([payload])
                except Exception as exc:
                    self._call(segment[-1][0], f"{type(exc).__name__}: {exc}", received, None)
                    refusing = True
                else:
                    self._call(segment[-1][0], None, received, times)

    def _call(
        self,
        last_id: int,
        error: str | None,
        received: list[tuple[int, float]],
        times: CommitTimes | None,
    ) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            loop.call_soon_threadsafe(self._completed, last_id, error, received, times)

    # -- on the event loop -------------------------------------------------------------------
    def submit(self, ws: WriteSet) -> None:
        """Queue ``ws`` for the next transaction (returns at once)."""
        if self._loop is None:
            raise RuntimeError("writer not started")
        entry = _Entry(self._next_id, ws, time.monotonic(), ws.n_rows > 0)
        self._next_id += 1
        self._inflight.append(entry)
        if entry.has_rows:
            if self._link is not None:  # process mode: written to its socket now, from here
                self._link.last_sent = entry.id
                self._link.send((entry.id, to_payload([ws])))
            else:
                self._outbox.put((entry.id, ws))
        elif not self._drain_scheduled:  # nothing to write: due once all before it are
            self._drain_scheduled = True
            self._loop.call_soon(self._completed, 0, None, [], None)

    def _completed(
        self,
        last_id: int,
        error: str | None,
        received: list[tuple[int, float]],
        times: CommitTimes | None,
    ) -> None:
        """Run the callbacks of every write set up to ``last_id`` (then of the empty ones
        right after, which waited only for those)."""
        self._drain_scheduled = False
        now = time.monotonic()
        m = self.metrics
        exc = WriterProcessError(error) if error is not None else None
        failed = 0
        if times is not None:
            m.commit.add(times.executed - times.begun)
            m.sync.add(times.synced - times.executed)
            m.write_seconds.add(times.synced - times.begun)
            m.reply.add(now - times.synced)
            for seconds, pages in times.checkpoints:
                m.checkpoint.add(seconds)
                m.checkpoint_pages.add(pages)
        sets = rows = 0
        r = 0
        inflight = self._inflight
        while inflight and (inflight[0].id <= last_id or not inflight[0].has_rows):
            entry = inflight.popleft()
            ws = entry.ws
            if entry.has_rows and times is not None:
                sets += 1
                rows += ws.n_rows
                while r < len(received) - 1 and received[r][0] < entry.id:
                    r += 1
                if received:
                    at = received[r][1]
                    m.handoff.add(at - entry.submitted)
                    m.wait.add(times.begun - at)
            if exc is not None and entry.id <= last_id:
                failed += 1
                self._run_on_error(ws, exc)
            else:
                for cb in ws.on_commit:
                    _safe(cb)
            self._done_id = entry.id
        if exc is not None and error != REFUSED:
            failed += self._fail_staged_after(exc)
        if failed:
            log.error("database write of %d write set(s) failed: %s", failed, error)
        if sets:
            m.batches_per_commit.add(sets)
            m.rows_per_commit.add(rows)
        if self._waiters:
            due = [w for w in self._waiters if w[0] <= self._done_id]
            self._waiters = [w for w in self._waiters if w[0] > self._done_id]
            for _, fut in due:
                if not fut.done():
                    fut.set_result(None)

    def _run_on_error(self, ws: WriteSet, exc: Exception) -> None:
        self.failing_commit = exc
        try:
            for cb in ws.on_error:
                _safe(cb, exc)
        finally:
            self.failing_commit = None

    def _fail_staged_after(self, exc: Exception) -> int:
        """After a failed commit, fail every write set submitted since: they were staged on
        top of its rows (a room's next ticks), so committing them alone would leave a gap in
        its log. The committing side refuses them until the resume word sent here."""
        n = 0
        while self._inflight:
            entry = self._inflight.popleft()
            if entry.has_rows:
                n += 1
                self._run_on_error(entry.ws, exc)
            else:
                for cb in entry.ws.on_commit:
                    _safe(cb)
            self._done_id = entry.id
        if self._link is not None:
            self._link.send(RESUME)  # after every write set sent so far
        elif self.mode == "thread":
            self._outbox.put(_RESUME_MARK)
        return n

    async def commit(self, ws: WriteSet) -> None:
        """Queue ``ws`` and wait until it is committed (raises what the write raised)."""
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()

        def done() -> None:
            if not fut.done():
                fut.set_result(None)

        def failed(exc: BaseException) -> None:
            if not fut.done():
                fut.set_exception(exc)

        ws.on_commit.append(done)
        ws.on_error.append(failed)
        self.submit(ws)
        await fut

    async def run_sync(self, fn: Callable[[], Any]) -> Any:
        """Run ``fn`` in the writer's own thread once every write set submitted before it is
        committed (e.g. an ORM insert); such calls run one at a time, in order."""
        await self.flush()
        return await asyncio.get_running_loop().run_in_executor(self._executor, fn)

    async def flush(self) -> None:
        """Wait until everything submitted so far is committed (or failed)."""
        upto = self._next_id - 1
        if self._loop is None or self._done_id >= upto:
            return
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._waiters.append((upto, fut))
        await fut


def _safe(cb: Callable[..., Any], *args: Any) -> None:
    try:
        cb(*args)
    except Exception:
        log.exception("writer callback failed")


__all__ = [
    "REFUSED",
    "RESUME",
    "TABLE_ORDER",
    "WRITER_GONE",
    "CommitTimes",
    "LeaseLost",
    "WriteSet",
    "Writer",
    "WriterProcessError",
    "is_lease_lost",
    "is_transient",
    "write_payload",
    "write_sets",
]
