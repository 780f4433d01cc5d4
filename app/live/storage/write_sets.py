"""What the live server writes, as data: a :class:`WriteSet` per transaction's share (rows to
insert, rows to update by id, callbacks) and its picklable payload; the batched statements that
write a payload are :mod:`app.data.repositories.trial_writes`."""

from __future__ import annotations

import logging
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from sqlalchemy import Engine, Table

from app.data import models
from app.data.base import table_of
from app.data.repositories import trial_writes
from app.data.repositories.trial_writes import TABLE_ORDER, Payload

log = logging.getLogger(__name__)


class WriteSet:
    """Rows for one transaction and what to do once it committed (or failed).

    Every room makes one per tick (merged into its clock's), so it is a plain class with
    slots: a dataclass with default factories took several times as long to make.
    """

    __slots__ = ("inserts", "on_commit", "on_error", "updates")

    def __init__(self) -> None:
        #: rows by table, in insertion order; a table is here only with rows
        self.inserts: dict[Table, list[dict[str, Any]]] = {}
        #: (table, id, values): ``UPDATE table SET values WHERE id = id``
        self.updates: list[tuple[Table, int, dict[str, Any]]] = []
        self.on_commit: list[Callable[[], None]] = []
        self.on_error: list[Callable[[BaseException], None]] = []

    def insert(self, model: type[models.Base], row: dict[str, Any]) -> None:
        table = table_of(model)
        rows = self.inserts.get(table)
        if rows is None:
            self.inserts[table] = [row]
        else:
            rows.append(row)

    def update(self, model: type[models.Base], row_id: int, **values: Any) -> None:
        self.updates.append((table_of(model), row_id, values))

    def __bool__(self) -> bool:
        return bool(self.updates or self.on_commit or any(self.inserts.values()))

    @property
    def n_rows(self) -> int:
        return len(self.updates) + sum(len(r) for r in self.inserts.values())

    def merge(self, other: WriteSet) -> None:
        inserts = self.inserts
        for table, rows in other.inserts.items():
            mine = inserts.get(table)
            if mine is None:
                inserts[table] = list(rows)
            else:
                mine.extend(rows)
        self.updates.extend(other.updates)
        self.on_commit.extend(other.on_commit)
        self.on_error.extend(other.on_error)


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


def write_payload(engine: Engine, payload: Payload) -> None:
    """Commit a payload's rows in one transaction (blocking; any thread)."""
    with engine.begin() as conn:
        trial_writes.write_rows(conn, payload)


__all__ = [
    "TABLE_ORDER",
    "Payload",
    "WriteSet",
    "merge_payloads",
    "to_payload",
    "write_payload",
    "write_sets",
]
