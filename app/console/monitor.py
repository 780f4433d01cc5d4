"""What the live monitor shows: pure row builders over the database, and a hub that pushes them.

`study_rows` reads one study in a handful of queries (participants, their last move, their
trials' outcomes); `study_snapshot` joins them with the live rooms' state (connected or not,
trial running), given as plain values (:func:`room_states`, taken on the event loop), so that
everything else can run in a reader thread. :class:`StudyRowsCache` reads the rows again only
when a cheap stamp query says the study's data changed (and at least every
``max_age`` seconds). `MonitorHub` computes a snapshot at most once per `period` per study,
however many experimenters watch, and hands every watcher the newest, encoded once (a slow
watcher skips snapshots, never queues them).
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from collections.abc import AsyncIterator, Callable, Mapping
from datetime import datetime
from typing import Any, NamedTuple

from sqlalchemy.orm import Session

from app.data.base import aware, utcnow
from app.data.repositories import monitoring
from app.study.flow import Flow, condition_orders
from app.study.interactions import summarise
from app.study.protocol import OUTCOME_NAMES, Protocol

STATUSES = ("active", "completed", "dropped", "excluded", "withdrawn")
#: the interaction events the monitor summarises
_WATCHED = ("hidden", "visible", "blur", "fullscreen_exit", "rtt")


def _slugs(protocol: Protocol, order: tuple[str, ...], cache: dict) -> tuple[str, ...]:
    if order not in cache:
        cache[order] = tuple(p.slug for p in Flow(protocol, order).pages)
    return cache[order]


def _seconds(since: datetime | None, now: datetime) -> float | None:
    return None if since is None else round((now - aware(since)).total_seconds(), 1)


def study_rows(s: Session, name: str) -> dict[str, Any]:
    """The study's participants with their last move and trial counts (database part)."""
    last_move = monitoring.last_moves(s, name)
    played = {r.participant_id: r for r in monitoring.played(s, name)}
    newest = {r.participant_id: r for r in monitoring.newest_trials(s, name)}
    participants: list[dict[str, Any]] = []
    for row in monitoring.participants(s, name):
        counts = played.get(row.id)
        trial = newest.get(row.id)
        participants.append(
            {
                "id": row.id,
                "code": row.code,
                "prolific_pid": row.prolific_pid,
                "order_row": row.order_row,
                "condition_order": list(row.condition_order),
                "position": row.position,
                "status": row.status,
                "outcome": row.outcome,
                "outcome_code": row.outcome_code,
                "excluded": bool(row.excluded),
                "entered_at": row.created_at,
                "moved_at": last_move.get(row.id) or row.created_at,
                "seen_at": row.updated_at,
                "trials_played": counts.trials if counts is not None else 0,
                "successes": counts.successes if counts is not None else 0,
                "trial_token": trial.token if trial is not None else None,
                "trial_status": trial.status if trial is not None else None,
            }
        )
    per_participant: dict[int, list[tuple[str, str, float | None, float | None]]] = {}
    for e in monitoring.interactions(s, name, _WATCHED):
        per_participant.setdefault(int(e.participant_id), []).append(
            (e.kind, e.page, e.client_ms, e.value)
        )
    for p in participants:
        p["interaction"] = summarise(per_participant.get(p["id"], []))
    return {"participants": participants, "visitors": monitoring.visitor_counts(s, name)}


def study_stamp(s: Session, name: str) -> tuple[Any, ...]:
    """A value that changes whenever :func:`study_rows` of the study would."""
    return monitoring.study_stamp(s, name)


class StudyRowsCache:
    """:func:`study_rows` per study, read again only when :func:`study_stamp` changes or the
    rows are older than ``max_age`` seconds. Safe to use from several reader threads."""

    def __init__(self, max_age: float = 10.0) -> None:
        self.max_age = max_age
        self._rows: dict[str, tuple[tuple[Any, ...], float, dict[str, Any]]] = {}
        self._lock = threading.Lock()
        self.reads = 0  # full reads (for tests and benchmarks)

    def rows(self, s: Session, name: str) -> dict[str, Any]:
        stamp = study_stamp(s, name)
        now = time.monotonic()
        with self._lock:
            cached = self._rows.get(name)
            if cached is not None and cached[0] == stamp and now - cached[1] < self.max_age:
                return cached[2]
        rows = study_rows(s, name)
        with self._lock:
            self._rows[name] = (stamp, now, rows)
            self.reads += 1
        return rows


class RoomState(NamedTuple):
    """What the monitor shows of a live room, taken on the event loop."""

    status: str
    connected: bool


def room_states(rooms: Mapping[str, Any]) -> dict[str, RoomState]:
    """The live manager's rooms (token -> room) as plain values a reader thread may use."""
    return {
        token: RoomState(str(room.status), bool(room.connections))
        for token, room in list(rooms.items())
    }


def study_snapshot(
    protocol: Protocol,
    rows: Mapping[str, Any],
    rooms: Mapping[str, RoomState],
    *,
    record: Any = None,
    now: datetime | None = None,
) -> dict[str, Any]:
    """The monitor's JSON: counts, counterbalancing progress and the participants table.

    `rooms` maps trial tokens to their live state (:func:`room_states`).
    """
    now = now or utcnow()
    orders = condition_orders(protocol)
    counts = dict.fromkeys(STATUSES, 0)
    outcomes = dict.fromkeys(OUTCOME_NAMES, 0)
    for name, n in rows.get("visitors", {}).items():
        outcomes[name] = outcomes.get(name, 0) + int(n)
    per_order = [
        {"row": i, "order": list(o), "completed": 0, "active": 0} for i, o in enumerate(orders)
    ]
    table = []
    slug_cache: dict[tuple[str, ...], tuple[str, ...]] = {}
    for p in rows["participants"]:
        counts[p["status"]] = counts.get(p["status"], 0) + 1
        if p.get("outcome"):
            outcomes[p["outcome"]] = outcomes.get(p["outcome"], 0) + 1
        if 0 <= p["order_row"] < len(per_order):
            if p["status"] == "completed":
                per_order[p["order_row"]]["completed"] += 1
            elif p["status"] == "active":
                per_order[p["order_row"]]["active"] += 1
        slugs = _slugs(protocol, tuple(p["condition_order"]), slug_cache)
        page = slugs[p["position"]] if 0 <= p["position"] < len(slugs) else "?"
        room = rooms.get(p["trial_token"]) if p["trial_token"] else None
        if room is not None:
            trial_live = room.status in ("pending", "running", "paused")
            connected = room.connected
        else:  # hosted by another worker (or none): the database's status says it
            trial_live = p["trial_status"] in ("pending", "running", "paused")
            connected = p["trial_status"] == "running"  # running = a connection is open
        table.append(
            {
                "code": p["code"],
                "prolific_pid": p["prolific_pid"],
                "order": "→".join(p["condition_order"]),
                "order_row": p["order_row"],
                "status": p["status"],
                "outcome": p.get("outcome"),
                "outcome_code": p.get("outcome_code"),
                "excluded": p["excluded"],
                "page": page,
                "position": p["position"],
                "on_page_s": _seconds(p["moved_at"], now),
                "seen_s": _seconds(p["seen_at"], now),
                "connected": connected,
                "trial": p["trial_token"] if trial_live else None,
                "trial_status": room.status if room is not None else p["trial_status"],
                "trials_played": p["trials_played"],
                "successes": p["successes"],
                "hidden_s": (p.get("interaction") or {}).get("hidden_s", 0.0),
                "blurs": (p.get("interaction") or {}).get("blurs", 0),
                "rtt_ms": (p.get("interaction") or {}).get("rtt_ms"),
            }
        )
    snapshot: dict[str, Any] = {
        "at": now.isoformat(timespec="seconds"),
        "counts": counts,
        "outcomes": outcomes,
        "total": len(table),
        "orders": per_order,
        "participants": table,
    }
    if record is not None:
        snapshot["study"] = {
            "name": record.name,
            "status": record.status,
            "target_completers": record.target_completers,
            "link": record.link,
        }
    return snapshot


class MonitorHub:
    """One producer per key (a study), many watchers; the newest value only."""

    def __init__(self, produce: Callable[[str], Any], period: float = 1.0) -> None:
        self.produce = produce  # async (key) -> JSON-able value
        self.period = period
        self._watchers: dict[str, set[asyncio.Queue[Any]]] = {}
        self._tasks: dict[str, asyncio.Task[None]] = {}

    def watchers(self, key: str) -> int:
        return len(self._watchers.get(key, ()))

    async def watch(self, key: str) -> AsyncIterator[Any]:
        queue: asyncio.Queue[Any] = asyncio.Queue(maxsize=1)
        self._watchers.setdefault(key, set()).add(queue)
        if key not in self._tasks or self._tasks[key].done():
            self._tasks[key] = asyncio.create_task(self._run(key))
        try:
            while True:
                yield await queue.get()
        finally:
            watchers = self._watchers.get(key)
            if watchers is not None:
                watchers.discard(queue)

    async def _run(self, key: str) -> None:
        loop = asyncio.get_running_loop()
        while self._watchers.get(key):
            started = loop.time()
            try:
                value = await self.produce(key)
            except Exception as exc:  # the monitor must not die with one bad read
                value = {"error": f"{type(exc).__name__}: {exc}"}
            for queue in list(self._watchers.get(key, ())):
                if queue.full():
                    with contextlib.suppress(asyncio.QueueEmpty):
                        queue.get_nowait()
                queue.put_nowait(value)
            await asyncio.sleep(max(0.05, self.period - (loop.time() - started)))
        self._tasks.pop(key, None)

    async def stop(self) -> None:
        for task in list(self._tasks.values()):
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._tasks.clear()


__all__ = [
    "STATUSES",
    "MonitorHub",
    "RoomState",
    "StudyRowsCache",
    "room_states",
    "study_rows",
    "study_snapshot",
    "study_stamp",
]
