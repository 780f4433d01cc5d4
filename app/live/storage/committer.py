"""The committing side of the writer: :class:`Committer` (one transaction per group of payloads,
timed by stage; WAL checkpoints beside the commits) and the writer process's main loop."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, Engine

from app.data.db import no_auto_checkpoint, wal_checkpoint
from app.data.repositories import hosting as hosting_repo
from app.data.repositories import trial_writes
from app.live.storage.write_sets import Payload, WriteSet, merge_payloads

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class CommitTimes:
    """When (``time.monotonic()``, the same clock in every process) one transaction began,
    finished its statements and was synced; and the WAL checkpoints run since the last one."""

    begun: float
    executed: float
    synced: float
    checkpoints: tuple[tuple[float, int], ...] = ()  # (seconds, pages)


class LeaseLost(RuntimeError):
    """A commit of rows of trials whose leases this worker no longer holds (shared hosting)."""


def trial_ids(payload: Payload) -> set[int]:
    """The trials whose rows ``payload`` writes."""
    inserts, updates = payload
    ids = {int(row["trial_id"]) for _name, rows in inserts for row in rows if "trial_id" in row}
    ids.update(int(row_id) for name, row_id, _values in updates if name == "trials")
    return ids


def check_leases(conn: Connection, worker: str, payload: Payload) -> None:
    """Raise :class:`LeaseLost` unless ``worker`` holds the lease of every trial ``payload``
    writes, and keep those leases from changing hands until this transaction ends.

    The lease rows are locked ``FOR SHARE``: a worker taking a lease over updates its row, so it
    waits for this commit, and its replay of the log then includes these rows; once it has
    taken one, this check fails. So a worker cut off for longer than its lease (a frozen
    process, a lost network) cannot write into a trial that another worker has taken over,
    whatever the clocks say.

    The trials' own rows are locked first (``FOR NO KEY UPDATE``, the lock this commit's
    ``UPDATE trials`` takes anyway), in id order: every transaction that touches a lease locks
    its trial's row before it (the lock order of :mod:`app.live.hosting.leases`), so a console's stop
    or a newcomer's handover request (trial row, then lease row) and this commit take turns
    instead of deadlocking.
    """
    wanted = trial_ids(payload)
    if not wanted:
        return
    hosting_repo.lock_trials(conn, wanted)
    lost = wanted - hosting_repo.held_leases(conn, worker, wanted)
    if lost:
        raise LeaseLost(f"worker {worker} does not hold the leases of trials {sorted(lost)}")


class Committer:
    """Commits groups of payloads, ONE transaction per group, timing each stage.

    ``sync_delay`` (s) sleeps after every COMMIT, as a slower disk's sync would: a bench-only
    setting to test the writer's behaviour on a slow disk. ``checkpoint_interval`` (SQLite):
    run WAL checkpoints in a thread of their own every that many seconds instead of inside the
    commit that crosses SQLite's 1000-page threshold (None: SQLite's automatic checkpoints).
    ``lease_holder`` (shared hosting): the worker whose leases every commit checks
    (:func:`check_leases`).
    """

    def __init__(
        self,
        engine: Engine,
        *,
        sync_delay: float = 0.0,
        checkpoint_interval: float | None = None,
        lease_holder: str | None = None,
    ) -> None:
        self.engine = engine
        self.sync_delay = sync_delay
        self.lease_holder = lease_holder
        self._checkpoints: list[tuple[float, int]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if checkpoint_interval is not None and engine.dialect.name == "sqlite":
            no_auto_checkpoint(engine)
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
                payload = merge_payloads(payloads)
                if self.lease_holder is not None:
                    check_leases(conn, self.lease_holder, payload)
                trial_writes.write_rows(conn, payload)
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
                    pages = wal_checkpoint(conn)
                    seconds = time.monotonic() - t0
            except Exception:  # a busy or failing checkpoint is retried at the next interval
                log.warning("WAL checkpoint failed", exc_info=True)
                continue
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
    lease_holder: str | None = None,
    commit_interval: float = 0.0,
) -> None:
    """Body of the writer process: group commit.

    It takes every message waiting in the pipe (each holds the rows of one or more write sets)
    and commits them all in ONE transaction; while that transaction syncs, what the server sends
    queues in the pipe and joins the next one. So commits per second fall as syncs get slower
    and nothing backs up behind a slow sync. The answer names the last write set committed (or
    the error) and the times of each stage. With ``commit_interval`` (s), a transaction begins
    no sooner than that after the one before began: what arrives meanwhile joins it, so there
    are at most 1 / ``commit_interval`` commits a second (the process's CPU is mostly per
    commit), and a write set waits up to that much longer for its commit and its callbacks.

    After a failed commit it refuses (answers :data:`REFUSED`, commits nothing) every message
    until the server's :data:`RESUME`: those were staged on top of the failed rows, and the
    server has failed them already. A respawned process starts refusing for the same reason.
    """
    import signal

    from app.data.db import make_engine

    # Ctrl-C or a SIGTERM to the whole process group (systemd's default KillMode) must not end
    # this process before the server has flushed to it: the server stops it, after its last
    # commit (or, killed itself, by the end of this socket)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    engine = make_engine(url, sqlite_synchronous=synchronous)
    committer = Committer(
        engine,
        sync_delay=sync_delay,
        checkpoint_interval=checkpoint_interval,
        lease_holder=lease_holder,
    )
    stopping = False
    last_begun = -commit_interval  # when the last commit began (none yet: long ago)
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
            # what arrives until ``commit_interval`` after the last commit began joins this one
            due = last_begun + commit_interval
            while conn.poll(max(0.0, due - time.monotonic())):
                message = conn.recv()
                if message is None:
                    stopping = True
                    break
                if message == RESUME:  # not refusing: nothing to resume
                    continue
                group.append((message, time.monotonic()))
            received = [(m[0], at) for m, at in group]
            last_id = group[-1][0][0]
            last_begun = time.monotonic()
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


def is_lease_lost(exc: BaseException | None) -> bool:
    """Whether a commit was refused because this worker lost a lease (:class:`LeaseLost`)."""
    return isinstance(exc, LeaseLost) or str(exc).startswith(LeaseLost.__name__ + ":")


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
