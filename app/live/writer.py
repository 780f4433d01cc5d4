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
import pickle
import queue
import struct
import threading
import time
from collections import defaultdict, deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import Connection, Engine, Table, bindparam, event, insert, update

from app.data import models
from app.data.schema import metadata
from app.live.metrics import LiveMetrics

log = logging.getLogger(__name__)

#: insert order (foreign keys: trials before the rows that point at them)
TABLE_ORDER: tuple[Table, ...] = tuple(
    m.__table__  # type: ignore[attr-defined]
    for m in (
        models.ParticipantSession,
        models.Trial,
        models.TrialInput,
        models.RelationalEventRow,
        models.GameEventRow,
        models.OutcomeRow,
        models.AutonomyChange,
        models.TrustWindow,
        models.TrialTransition,
    )
)


@dataclass
class WriteSet:
    """Rows for one transaction and what to do once it committed (or failed)."""

    inserts: dict[Table, list[dict[str, Any]]] = field(default_factory=lambda: defaultdict(list))
    #: (table, id, values): ``UPDATE table SET values WHERE id = id``
    updates: list[tuple[Table, int, dict[str, Any]]] = field(default_factory=list)
    on_commit: list[Callable[[], None]] = field(default_factory=list)
    on_error: list[Callable[[BaseException], None]] = field(default_factory=list)

    def insert(self, model: type[models.Base], row: dict[str, Any]) -> None:
        self.inserts[model.__table__].append(row)  # type: ignore[attr-defined]

    def update(self, model: type[models.Base], row_id: int, **values: Any) -> None:
        self.updates.append((model.__table__, row_id, values))  # type: ignore[attr-defined]

    def __bool__(self) -> bool:
        return bool(self.updates or self.on_commit or any(self.inserts.values()))

    @property
    def n_rows(self) -> int:
        return len(self.updates) + sum(len(r) for r in self.inserts.values())

    def merge(self, other: WriteSet) -> None:
        for table, rows in other.inserts.items():
            self.inserts[table].extend(rows)
        self.updates.extend(other.updates)
        self.on_commit.extend(other.on_commit)
        self.on_error.extend(other.on_error)


Payload = tuple[list[tuple[str, list[dict[str, Any]]]], list[tuple[str, int, dict[str, Any]]]]


def to_payload(sets: list[WriteSet]) -> Payload:
    """The rows of ``sets`` by table name (picklable, for the writer process)."""
    inserts: dict[str, list[dict[str, Any]]] = defaultdict(list)
    updates: list[tuple[str, int, dict[str, Any]]] = []
    for ws in sets:
        for table, rows in ws.inserts.items():
            if rows:
                inserts[table.name].extend(rows)
        updates.extend((table.name, row_id, values) for table, row_id, values in ws.updates)
    return list(inserts.items()), updates


def write_sets(engine: Engine, sets: list[WriteSet]) -> None:
    """Commit every row of ``sets`` in one transaction (blocking; any thread)."""
    write_payload(engine, to_payload(sets))


def merge_payloads(payloads: list[Payload]) -> Payload:
    """One payload with the rows of ``payloads``, in order (one transaction for all)."""
    if len(payloads) == 1:
        return payloads[0]
    inserts: dict[str, list[dict[str, Any]]] = defaultdict(list)
    updates: list[tuple[str, int, dict[str, Any]]] = []
    for ins, upd in payloads:
        for name, rows in ins:
            inserts[name].extend(rows)
        updates.extend(upd)
    return list(inserts.items()), updates


def _statements(conn: Connection, payload: Payload) -> None:
    tables = metadata.tables
    insert_rows = {tables[name]: rows for name, rows in payload[0]}
    updates: dict[tuple[Table, tuple[str, ...]], list[tuple[int, dict[str, Any]]]] = defaultdict(
        list
    )
    for name, row_id, values in payload[1]:
        updates[(tables[name], tuple(sorted(values)))].append((row_id, values))
    ordered = [t for t in TABLE_ORDER if t in insert_rows]
    ordered += [t for t in insert_rows if t not in TABLE_ORDER]
    for table in ordered:
        _insert_many(conn, table, insert_rows[table])
    for (table, keys), rows in updates.items():
        _update_many(conn, table, keys, rows)


def write_payload(engine: Engine, payload: Payload) -> None:
    """Commit a payload's rows in one transaction.

    Rows are written as multi-row ``INSERT ... VALUES (...), (...)`` statements and, on SQLite,
    same-shaped updates as one ``UPDATE ... CASE`` statement: a handful of driver calls per
    transaction instead of one per row. That matters in a thread: the driver releases the GIL
    around every statement, and with the event loop busy each release costs the writer up to a
    switch interval to get it back (per-row statements made a 500-row commit take seconds).
    """
    with engine.begin() as conn:
        _statements(conn, payload)


@dataclass(frozen=True, slots=True)
class CommitTimes:
    """When (``time.monotonic()``, the same clock in every process) one transaction began,
    finished its statements and was synced; and the WAL checkpoints run since the last one."""

    begun: float
    executed: float
    synced: float
    checkpoints: tuple[tuple[float, int], ...] = ()  # (seconds, pages)


class Committer:
    """Commits groups of payloads, ONE transaction per group, timing each stage.

    ``sync_delay`` (s) sleeps after every COMMIT, as a slower disk's sync would: a bench-only
    setting to test the writer's behaviour on a slow disk. ``checkpoint_interval`` (SQLite):
    run WAL checkpoints in a thread of their own every that many seconds instead of inside the
    commit that crosses SQLite's 1000-page threshold (None: SQLite's automatic checkpoints).
    """

    def __init__(
        self,
        engine: Engine,
        *,
        sync_delay: float = 0.0,
        checkpoint_interval: float | None = None,
    ) -> None:
        self.engine = engine
        self.sync_delay = sync_delay
        self._checkpoints: list[tuple[float, int]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if checkpoint_interval is not None and engine.dialect.name == "sqlite":

            @event.listens_for(engine, "connect")
            def _no_auto_checkpoint(dbapi_connection: Any, _record: Any) -> None:
                dbapi_connection.execute("PRAGMA wal_autocheckpoint=0")

            self._thread = threading.Thread(
                target=self._checkpoint_loop,
                args=(checkpoint_interval,),
                name="sartrust-checkpoint",
                daemon=True,
            )
            self._thread.start()

    def commit(self, payloads: list[Payload]) -> CommitTimes:
        with self.engine.connect() as conn:
            trans = conn.begin()
            begun = time.monotonic()
            try:
                _statements(conn, merge_payloads(payloads))
                executed = time.monotonic()
                trans.commit()
            except BaseException:
                trans.rollback()
                raise
        if self.sync_delay:
            time.sleep(self.sync_delay)
        synced = time.monotonic()
        with self._lock:
            checkpoints, self._checkpoints = tuple(self._checkpoints), []
        return CommitTimes(begun, executed, synced, checkpoints)

    def _checkpoint_loop(self, interval: float) -> None:
        """PASSIVE checkpoints beside the commits: WAL mode lets one run while a transaction
        commits, so the commit path never copies pages into the database itself."""
        while not self._stop.wait(interval):
            try:
                with self.engine.connect() as conn:
                    t0 = time.monotonic()
                    row = conn.exec_driver_sql("PRAGMA wal_checkpoint(PASSIVE)").fetchone()
                    seconds = time.monotonic() - t0
            except Exception:  # a busy or failing checkpoint is retried at the next interval
                log.warning("WAL checkpoint failed", exc_info=True)
                continue
            pages = int(row[2]) if row is not None and row[2] is not None else 0
            if pages > 0:
                with self._lock:
                    self._checkpoints.append((seconds, pages))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)


#: (last write-set id, error or None, [(last id of each message, received at)], CommitTimes)
Reply = tuple[int, str | None, list[tuple[int, float]], CommitTimes | None]


def _writer_process(
    url: str,
    synchronous: str,
    conn: Any,
    sync_delay: float = 0.0,
    checkpoint_interval: float | None = None,
    refusing: bool = False,
) -> None:
    """Body of the writer process: group commit.

    It takes every message waiting in the pipe (each holds the rows of one or more write sets)
    and commits them all in ONE transaction; while that transaction syncs, what the server sends
    queues in the pipe and joins the next one. So commits per second fall as syncs get slower
    and nothing backs up behind a slow sync. The answer names the last write set committed (or
    the error) and the times of each stage.

    After a failed commit it refuses (answers :data:`REFUSED`, commits nothing) every message
    until the server's :data:`RESUME`: those were staged on top of the failed rows, and the
    server has failed them already. A respawned process starts refusing for the same reason.
    """
    import signal

    from app.data.db import make_engine

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the server's Ctrl-C: the parent stops us
    engine = make_engine(url, sqlite_synchronous=synchronous)
    committer = Committer(engine, sync_delay=sync_delay, checkpoint_interval=checkpoint_interval)
    stopping = False
    try:
        while not stopping:
            try:
                message = conn.recv()
            except (EOFError, OSError):  # the server is gone
                break
            if message is None:
                break
            if message == RESUME:
                refusing = False
                continue
            if refusing:
                conn.send((message[0], REFUSED, [(message[0], time.monotonic())], None))
                continue
            group = [(message, time.monotonic())]
            while conn.poll():
                message = conn.recv()
                if message is None:
                    stopping = True
                    break
                if message == RESUME:  # not refusing: nothing to resume
                    continue
                group.append((message, time.monotonic()))
            received = [(m[0], at) for m, at in group]
            last_id = group[-1][0][0]
            try:
                times = committer.commit([m[1] for m, _ in group])
            except Exception as exc:
                reply: Reply = (last_id, f"{type(exc).__name__}: {exc}", received, None)
                refusing = True
            else:
                reply = (last_id, None, received, times)
            conn.send(reply)
    except (EOFError, OSError):
        pass
    finally:
        committer.close()
        engine.dispose()


class WriterProcessError(RuntimeError):
    """The writer process refused a transaction (or died)."""


WRITER_GONE = "the writer process is gone"
#: the answer to a write set sent after a failed commit, before the server's RESUME
REFUSED = "refused: staged after a failed commit"
#: the server's word that write sets sent from now on were staged after the failure's handling
RESUME = "resume"
#: the same word in the thread mode's outbox (between write sets)
_RESUME_MARK: tuple[int, WriteSet] = (-1, WriteSet())


def is_transient(exc: BaseException) -> bool:
    """Whether a failed commit may succeed later as it is: the storage refused it (full disk,
    read-only file or database, I/O error) or the writer process died. Anything else (a
    constraint, a bug) would fail again."""
    from app.data.db import storage_failure

    if str(exc).startswith(WRITER_GONE):
        return True
    return storage_failure(exc) is not None


def _segments(taken: list[tuple[int, WriteSet]]) -> list[list[tuple[int, WriteSet]] | None]:
    """``taken`` split at each resume mark (None in the result)."""
    out: list[list[tuple[int, WriteSet]] | None] = []
    run: list[tuple[int, WriteSet]] = []
    for item in taken:
        if item is _RESUME_MARK:
            if run:
                out.append(run)
            out.append(None)
            run = []
        else:
            run.append(item)
    if run:
        out.append(run)
    return out


_PLACEHOLDER = {"qmark": "?", "format": "%s", "pyformat": "%s"}
#: bound parameters per statement, at most (SQLite's limit is 32766 since 3.32)
_MAX_PARAMS = 30_000
_MAX_ROWS = 500


def _processors(conn: Connection, table: Table, keys: tuple[str, ...]) -> list[Any]:
    dialect = conn.dialect
    return [table.c[k].type.dialect_impl(dialect).bind_processor(dialect) for k in keys]


def _insert_many(conn: Connection, table: Table, rows: list[dict[str, Any]]) -> None:
    ph = _PLACEHOLDER.get(conn.dialect.paramstyle)
    by_keys: dict[tuple[str, ...], list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        by_keys[tuple(row)].append(row)
    for keys, group in by_keys.items():
        if ph is None:
            conn.execute(insert(table), group)
            continue
        procs = _processors(conn, table, keys)
        quote = conn.dialect.identifier_preparer.quote
        head = f"INSERT INTO {quote(table.name)} ({', '.join(quote(k) for k in keys)}) VALUES "
        one = "(" + ", ".join([ph] * len(keys)) + ")"
        step = max(1, min(_MAX_ROWS, _MAX_PARAMS // len(keys)))
        for i in range(0, len(group), step):
            chunk = group[i : i + step]
            params: list[Any] = []
            for row in chunk:
                for k, proc in zip(keys, procs, strict=True):
                    v = row[k]
                    params.append(proc(v) if proc is not None else v)
            conn.exec_driver_sql(head + ", ".join([one] * len(chunk)), tuple(params))


def _update_many(
    conn: Connection, table: Table, keys: tuple[str, ...], rows: list[tuple[int, dict[str, Any]]]
) -> None:
    if len(rows) == 1 or conn.dialect.name != "sqlite" or "id" in keys:
        stmt = (
            update(table)
            .where(table.c.id == bindparam("b_id"))
            .values({k: bindparam(f"b_{k}") for k in keys})
        )
        conn.execute(stmt, [{"b_id": rid, **{f"b_{k}": v[k] for k in keys}} for rid, v in rows])
        return
    # SQLite: UPDATE t SET k = CASE id WHEN ? THEN ? ... END, ... WHERE id IN (?, ...)
    latest: dict[int, dict[str, Any]] = {}
    for rid, values in rows:  # a later update of the same row wins, as executemany would
        latest[rid] = values
    procs = _processors(conn, table, keys)
    quote = conn.dialect.identifier_preparer.quote
    per_row = 2 * len(keys) + 1
    ids = list(latest)
    step = max(1, min(_MAX_ROWS, _MAX_PARAMS // per_row))
    for i in range(0, len(ids), step):
        chunk = ids[i : i + step]
        params: list[Any] = []
        sets = []
        for k, proc in zip(keys, procs, strict=True):
            whens = []
            for rid in chunk:
                v = latest[rid][k]
                params.extend((rid, proc(v) if proc is not None else v))
                whens.append("WHEN ? THEN ?")
            sets.append(f"{quote(k)} = CASE {quote('id')} {' '.join(whens)} END")
        params.extend(chunk)
        sql = (
            f"UPDATE {quote(table.name)} SET {', '.join(sets)} "
            f"WHERE {quote('id')} IN ({', '.join(['?'] * len(chunk))})"
        )
        conn.exec_driver_sql(sql, tuple(params))


class _ProcessLink:
    """The event loop's end of the socket to a writer process: write sets are written to it
    from the loop (buffered when the socket is full) and answers read by the loop's selector,
    so no thread (and no GIL hand-off) sits between a tick and its commit. The framing is
    multiprocessing's (a 4-byte big-endian length, or -1 and an 8-byte one, then the pickle),
    so the process reads it with ``Connection.recv``."""

    def __init__(self, writer: Writer, sock: Any, loop: asyncio.AbstractEventLoop) -> None:
        self.writer = writer
        self.sock = sock
        self.loop = loop
        self.fd = sock.fileno()
        self.inbox = bytearray()
        self.outbox = bytearray()
        self.last_sent = 0  # the last write set id written to this process
        self.closed = asyncio.Event()
        loop.add_reader(self.fd, self._readable)

    def send(self, message: Any) -> None:
        if self.closed.is_set():
            return  # a new process takes the next write sets; this one's are failed
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        n = len(data)
        head = struct.pack("!i", n) if n <= 0x7FFFFFFF else struct.pack("!iQ", -1, n)
        if self.outbox:
            self.outbox += head + data
            return
        data = head + data
        try:
            sent = self.sock.send(data)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError as exc:
            self._lost(exc)
            return
        if sent < len(data):
            self.outbox += data[sent:]
            self.loop.add_writer(self.fd, self._writable)

    def _writable(self) -> None:
        try:
            sent = self.sock.send(self.outbox)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._lost(exc)
            return
        del self.outbox[:sent]
        if not self.outbox:
            self.loop.remove_writer(self.fd)

    def _readable(self) -> None:
        try:
            data = self.sock.recv(1 << 20)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._lost(exc)
            return
        if not data:
            self._lost(None)
            return
        buf = self.inbox
        buf += data
        while len(buf) >= 4:
            (n,) = struct.unpack_from("!i", buf)
            head = 4
            if n == -1:
                if len(buf) < 12:
                    return
                (n,) = struct.unpack_from("!Q", buf, 4)
                head = 12
            if len(buf) < head + n:
                return
            reply: Reply = pickle.loads(bytes(buf[head : head + n]))
            del buf[: head + n]
            self.writer._completed(*reply)

    def _lost(self, exc: BaseException | None) -> None:
        if self.closed.is_set():
            return
        self.close()
        self.writer._link_lost(self, exc)

    def close(self) -> None:
        if not self.closed.is_set():
            self.closed.set()
            self.loop.remove_reader(self.fd)
            self.loop.remove_writer(self.fd)
            self.sock.close()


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
    ``checkpoint_interval`` moves SQLite's WAL checkpoints into a thread of the writer process.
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
    ) -> None:
        if mode not in ("thread", "process"):
            raise ValueError(f"writer mode must be 'thread' or 'process', not {mode!r}")
        self.engine = engine
        self.metrics = metrics or LiveMetrics()
        self.mode = mode
        self.sqlite_synchronous = sqlite_synchronous
        self.sync_delay = sync_delay
        self.checkpoint_interval = checkpoint_interval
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
        self._committer = Committer(self.engine, sync_delay=self.sync_delay)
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

    def _take(self) -> list[tuple[int, WriteSet]] | None:
        """Block for the next write set, then take every other one waiting (None: stop)."""
        first = self._outbox.get()
        if first is None:
            return None
        taken = [first]
        while True:
            try:
                item = self._outbox.get_nowait()
            except queue.Empty:
                return taken
            if item is None:
                self._outbox.put(None)  # after these
                return taken
            taken.append(item)

    def _commit_loop(self) -> None:
        """Thread mode: group commit in this thread."""
        refusing = False  # after a failed commit, until the resume mark (as the process)
        while True:
            taken = self._take()
            if taken is None:
                return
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
        ws.on_commit.append(lambda: fut.done() or fut.set_result(None))
        ws.on_error.append(lambda exc: fut.done() or fut.set_exception(exc))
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
    "TABLE_ORDER",
    "CommitTimes",
    "Committer",
    "WriteSet",
    "Writer",
    "WriterProcessError",
    "is_transient",
    "merge_payloads",
    "write_payload",
    "write_sets",
]
