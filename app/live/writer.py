"""The one database writer of the live server: group commit in a worker thread.

Everything the live server writes goes through :class:`Writer`: a :class:`WriteSet` holds rows to
insert, rows to update by id, and callbacks to run on the event loop once the transaction has
committed (this is where acknowledgements are sent). The writer takes every write set that is
waiting, commits them all in ONE transaction in its own thread (so the tick loop keeps stepping
while SQLite fsyncs), then runs their callbacks in submission order. Under load this batches the
ticks of all rooms into one commit per tick, or fewer.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections import defaultdict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import Connection, Engine, Table, bindparam, insert, update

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


def write_payload(engine: Engine, payload: Payload) -> None:
    """Commit a payload's rows in one transaction.

    Rows are written as multi-row ``INSERT ... VALUES (...), (...)`` statements and, on SQLite,
    same-shaped updates as one ``UPDATE ... CASE`` statement: a handful of driver calls per
    transaction instead of one per row. That matters in a thread: the driver releases the GIL
    around every statement, and with the event loop busy each release costs the writer up to a
    switch interval to get it back (per-row statements made a 500-row commit take seconds).
    """
    tables = metadata.tables
    insert_rows = {tables[name]: rows for name, rows in payload[0]}
    updates: dict[tuple[Table, tuple[str, ...]], list[tuple[int, dict[str, Any]]]] = defaultdict(
        list
    )
    for name, row_id, values in payload[1]:
        updates[(tables[name], tuple(sorted(values)))].append((row_id, values))
    with engine.begin() as conn:
        ordered = [t for t in TABLE_ORDER if t in insert_rows]
        ordered += [t for t in insert_rows if t not in TABLE_ORDER]
        for table in ordered:
            _insert_many(conn, table, insert_rows[table])
        for (table, keys), rows in updates.items():
            _update_many(conn, table, keys, rows)


def _writer_process(url: str, synchronous: str, conn: Any) -> None:
    """Body of the writer process: commit each payload received, answer None or the error."""
    import signal

    from app.data.db import make_engine

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the server's Ctrl-C: the parent stops us
    engine = make_engine(url, sqlite_synchronous=synchronous)
    try:
        while True:
            try:
                payload = conn.recv()
            except (EOFError, OSError):  # the server is gone
                break
            if payload is None:
                break
            try:
                write_payload(engine, payload)
            except Exception as exc:
                conn.send(f"{type(exc).__name__}: {exc}")
            else:
                conn.send(None)
    finally:
        engine.dispose()


class WriterProcessError(RuntimeError):
    """The writer process refused a transaction (or died)."""


WRITER_GONE = "the writer process is gone"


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


class Writer:
    """Serialises all live writes with group commit, in a thread or a separate process.

    ``mode="process"`` (the server's default) runs the SQL in a child process fed through a
    pipe, so the database work runs on another core and never competes with the tick loop for
    the GIL; the thread only ships the rows and waits. ``mode="thread"`` does the SQL in the
    thread itself. Either way the callbacks run on the loop after the commit.
    """

    def __init__(
        self,
        engine: Engine,
        metrics: LiveMetrics | None = None,
        *,
        mode: str = "thread",
        sqlite_synchronous: str = "FULL",
    ) -> None:
        if mode not in ("thread", "process"):
            raise ValueError(f"writer mode must be 'thread' or 'process', not {mode!r}")
        self.engine = engine
        self.metrics = metrics or LiveMetrics()
        self.mode = mode
        self.sqlite_synchronous = sqlite_synchronous
        self._proc: Any = None
        self._pipe: Any = None
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sartrust-db")
        self._queue: asyncio.Queue[WriteSet] | None = None
        self._task: asyncio.Task[None] | None = None
        self._idle: asyncio.Event | None = None
        #: the error of the commit whose ``on_error`` callbacks are running now, else None (so
        #: a callback can tell a refused commit from other failures)
        self.failing_commit: Exception | None = None

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        if self.mode == "process":
            self._spawn()
        self._queue = asyncio.Queue()
        self._idle = asyncio.Event()
        self._idle.set()
        self._task = asyncio.get_running_loop().create_task(self._run(), name="sartrust-writer")

    async def stop(self) -> None:
        await self.flush()
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        self._executor.shutdown(wait=True)
        if self._proc is not None:
            with contextlib.suppress(Exception):
                self._pipe.send(None)
            self._proc.join(10)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(5)
            self._pipe.close()
            self._proc = None

    def _spawn(self) -> None:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        self._pipe, child = ctx.Pipe()
        url = self.engine.url.render_as_string(hide_password=False)
        self._proc = ctx.Process(
            target=_writer_process,
            args=(url, self.sqlite_synchronous, child),
            name="sartrust-writer",
            daemon=True,
        )
        self._proc.start()
        child.close()

    def _commit(self, sets: list[WriteSet]) -> None:
        """One transaction for ``sets`` (in the executor thread)."""
        if self._proc is None:
            write_sets(self.engine, sets)
            return
        try:
            self._pipe.send(to_payload(sets))
            reply = self._pipe.recv()
        except (EOFError, OSError) as exc:
            # whether this transaction committed is unknown: its rooms stop (on_error); the
            # next transactions go to a new writer process
            log.error("the writer process is gone (%s); starting a new one", exc)
            with contextlib.suppress(Exception):
                self._pipe.close()
                self._proc.join(1)
            self._spawn()
            raise WriterProcessError(f"{WRITER_GONE} ({exc})") from None
        if reply is not None:
            raise WriterProcessError(reply)

    # -- use -------------------------------------------------------------------------------
    def submit(self, ws: WriteSet) -> None:
        """Queue ``ws`` for the next transaction (returns at once)."""
        if self._queue is None:
            raise RuntimeError("writer not started")
        self._idle.clear()  # type: ignore[union-attr]
        self._queue.put_nowait(ws)

    async def commit(self, ws: WriteSet) -> None:
        """Queue ``ws`` and wait until it is committed (raises what the write raised)."""
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        ws.on_commit.append(lambda: fut.done() or fut.set_result(None))
        ws.on_error.append(lambda exc: fut.done() or fut.set_exception(exc))
        self.submit(ws)
        await fut

    async def run_sync(self, fn: Callable[[], Any]) -> Any:
        """Run ``fn`` in the writer thread (between transactions), e.g. an ORM insert."""
        return await asyncio.get_running_loop().run_in_executor(self._executor, fn)

    async def flush(self) -> None:
        """Wait until everything submitted so far is committed."""
        if self._idle is not None:
            await self._idle.wait()

    # -- the loop ----------------------------------------------------------------------------
    async def _run(self) -> None:
        assert self._queue is not None and self._idle is not None
        loop = asyncio.get_running_loop()
        while True:
            sets = [await self._queue.get()]
            while not self._queue.empty():
                sets.append(self._queue.get_nowait())
            t0 = time.perf_counter()
            try:
                wrote = any(ws.n_rows for ws in sets)
                if wrote:
                    await loop.run_in_executor(self._executor, self._commit, sets)
                # else: nothing to write; earlier sets are committed already (FIFO)
            except Exception as exc:
                log.exception("database write of %d set(s) failed", len(sets))
                self._fail(sets + self._take_waiting(), exc)
            else:
                if wrote:
                    self.metrics.write_seconds.add(time.perf_counter() - t0)
                    self.metrics.batches_per_commit.add(len(sets))
                for ws in sets:
                    for cb in ws.on_commit:
                        _safe(cb)
            if self._queue.empty():
                self._idle.set()

    def _take_waiting(self) -> list[WriteSet]:
        """Every set still queued. After a failed commit they fail with it: they were staged on
        top of its rows (a room's next tick), so committing them alone would leave a gap."""
        assert self._queue is not None
        waiting = []
        while not self._queue.empty():
            waiting.append(self._queue.get_nowait())
        return waiting

    def _fail(self, sets: list[WriteSet], exc: Exception) -> None:
        self.failing_commit = exc
        try:
            for ws in sets:
                for cb in ws.on_error:
                    _safe(cb, exc)
        finally:
            self.failing_commit = None


def is_transient(exc: BaseException) -> bool:
    """Whether a failed commit may succeed later as it is: the storage refused it (full disk,
    read-only file or database, I/O error) or the writer process died. Anything else (a
    constraint, a bug) would fail again."""
    from app.data.db import storage_failure

    if isinstance(exc, WriterProcessError) and str(exc).startswith(WRITER_GONE):
        return True
    return storage_failure(exc) is not None


def _safe(cb: Callable[..., Any], *args: Any) -> None:
    try:
        cb(*args)
    except Exception:
        log.exception("writer callback failed")


__all__ = ["TABLE_ORDER", "WriteSet", "Writer", "WriterProcessError", "is_transient", "write_sets"]
