"""The live server's batched writes: a payload's rows (by table name, picklable: what the
writer thread or process is sent) written in the caller's transaction as a handful of
statements.

Rows are written as multi-row ``INSERT ... VALUES (...), (...)`` statements and, on SQLite,
same-shaped updates as one ``UPDATE ... CASE`` statement: a handful of driver calls per
transaction instead of one per row. That matters in a thread: the driver releases the GIL
around every statement, and with the event loop busy each release costs the writer up to a
switch interval to get it back (per-row statements made a 500-row commit take seconds).
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

from sqlalchemy import Connection, Table, bindparam, insert, update

from app.data import models
from app.data.base import table_of
from app.data.schema import metadata

#: insert order (foreign keys: trials before the rows that point at them)
TABLE_ORDER: tuple[Table, ...] = tuple(
    table_of(m)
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


#: (inserts: [(table name, rows)], updates: [(table name, id, values)])
Payload = tuple[list[tuple[str, list[dict[str, Any]]]], list[tuple[str, int, dict[str, Any]]]]


def write_rows(conn: Connection, payload: Payload) -> None:
    """Write every row of ``payload`` in ``conn``'s transaction (inserts in :data:`TABLE_ORDER`,
    then the updates, same-shaped ones batched); the caller commits."""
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


__all__ = ["TABLE_ORDER", "Payload", "write_rows"]
