"""Writers: CSV with fixed formatting, the JSON bundle, ``datapackage.json`` and ``codebook.md``.

Formatting is fixed so that two exports of the same data are byte-identical: UTF-8, ``\\n``
line ends, a header row; floats as the shortest text that reads back to the same double
(``repr``), integers as digits, booleans ``true``/``false``, times ISO 8601 in UTC with ``Z``
(microseconds), missing values as the empty cell; JSON with sorted keys.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any, TextIO

from app.data.export.schema import Column, Table

PROFILE = "tabular-data-package"


def cell(value: Any) -> str:
    """One value as CSV text."""
    if value is None:
        return ""
    if value is True:
        return "true"
    if value is False:
        return "false"
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"non-finite number {value!r} in the export")
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, datetime):
        return iso(value)
    return str(value)


def iso(t: datetime) -> str:
    return t.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def json_value(value: Any) -> Any:
    if isinstance(value, datetime):
        return iso(value)
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"non-finite number {value!r} in the export")
    return value


class Progress:
    """One line per file on stderr, rewritten in place on a terminal, every ~0.5 s."""

    def __init__(self, stream: TextIO | None = None, *, quiet: bool = False) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = 0.0

    def update(self, name: str, done: int, total: int | None, *, final: bool = False) -> None:
        if self.quiet:
            return
        now = time.monotonic()
        if not final and now - self._last < 0.5:
            return
        self._last = now
        of = f"/{total}" if total is not None else ""
        pct = f" ({100 * done / total:.0f}%)" if total else ""
        line = f"{name}: {done}{of} rows{pct}"
        if self.tty:
            self.stream.write("\r" + line + ("\n" if final else ""))
        elif final:
            self.stream.write(line + "\n")
        self.stream.flush()


def _number(value: Any) -> Any:
    if value.__class__ is float and value - value == 0.0:  # finite float: csv writes repr()
        return value
    return cell(value)


_BOOLEAN = {True: "true", False: "false", None: ""}


def _formatters(table: Table) -> list[tuple[int, Callable[[Any], Any]]]:
    """(column index, formatter) for the columns whose values the csv module would not write
    as :func:`cell` does; strings, integers and None it writes the same way itself."""
    out: list[tuple[int, Callable[[Any], Any]]] = []
    for i, c in enumerate(table.columns):
        if c.type == "number":
            out.append((i, _number))
        elif c.type == "boolean":
            out.append((i, _BOOLEAN.__getitem__))
        elif c.type == "datetime":
            out.append((i, cell))
    return out


def write_csv(
    path: Path,
    table: Table,
    rows: Iterable[Sequence[Any]],
    *,
    total: int | None = None,
    progress: Progress | None = None,
) -> int:
    """Write `rows` under `table`'s header; return the number of rows."""
    n = 0
    width = len(table.columns)
    formatters = _formatters(table)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(table.header)
        for row in rows:
            if len(row) != width:
                raise ValueError(f"{table.file}: a row of {len(row)} values for {width} columns")
            out = list(row)
            for i, f in formatters:
                out[i] = f(out[i])
            writer.writerow(out)
            n += 1
            if progress is not None and n % 10000 == 0:
                progress.update(table.file, n, total)
    if progress is not None:
        progress.update(table.file, n, total, final=True)
    return n


def write_json(path: Path, document: Any) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(document, fh, sort_keys=True, indent=1, ensure_ascii=False, default=json_value)
        fh.write("\n")


# -- the Data Package and the codebook, from the column descriptions ---------------------------
def field_schema(c: Column) -> dict[str, Any]:
    f: dict[str, Any] = {"name": c.name, "type": c.type, "description": c.description}
    if c.type == "datetime":
        f["format"] = "%Y-%m-%dT%H:%M:%S.%fZ"
    if c.type == "boolean":
        f["trueValues"] = ["true"]
        f["falseValues"] = ["false"]
    if c.unit:
        f["unit"] = c.unit
    constraints: dict[str, Any] = {}
    if c.required:
        constraints["required"] = True
    if c.enum:
        constraints["enum"] = list(c.enum)
    if c.minimum is not None:
        constraints["minimum"] = c.minimum
    if c.maximum is not None:
        constraints["maximum"] = c.maximum
    if constraints:
        f["constraints"] = constraints
    return f


def table_schema(table: Table) -> dict[str, Any]:
    schema: dict[str, Any] = {
        "fields": [field_schema(c) for c in table.columns],
        "missingValues": [""],
    }
    if table.primary_key:
        schema["primaryKey"] = list(table.primary_key)
    if table.foreign_keys:
        schema["foreignKeys"] = [
            {
                "fields": list(fk.fields),
                "reference": {"resource": fk.table, "fields": list(fk.reference)},
            }
            for fk in table.foreign_keys
        ]
    return schema


def datapackage(
    tables: Sequence[Table], *, name: str, title: str, rows: dict[str, int] | None = None
) -> dict[str, Any]:
    """A Frictionless Data Package describing `tables` (one CSV resource each)."""
    resources = []
    for t in tables:
        r: dict[str, Any] = {
            "name": t.name,
            "path": t.file,
            "profile": "tabular-data-resource",
            "format": "csv",
            "mediatype": "text/csv",
            "encoding": "utf-8",
            "description": f"One row per {t.row}. {t.description}",
            "dialect": {"delimiter": ",", "header": True, "lineTerminator": "\n"},
            "schema": table_schema(t),
        }
        if rows is not None and t.name in rows:
            r["rows"] = rows[t.name]
        resources.append(r)
    return {"profile": PROFILE, "name": name, "title": title, "resources": resources}


def _escape(text: str) -> str:
    return text.replace("|", "\\|")


def column_markdown(table: Table) -> list[str]:
    lines = [
        f"### `{table.file}`",
        "",
        f"One row per {table.row}. {table.description}",
        "",
    ]
    if table.primary_key:
        lines.append(f"Key: {', '.join(f'`{k}`' for k in table.primary_key)}.")
    for fk in table.foreign_keys:
        lines.append(
            f"`{', '.join(fk.fields)}` refers to `{fk.table}.csv` (`{', '.join(fk.reference)}`)."
        )
    if table.primary_key or table.foreign_keys:
        lines.append("")
    lines += ["| column | type | unit | description | allowed values |", "|---|---|---|---|---|"]
    for c in table.columns:
        allowed = []
        if c.enum:
            allowed.append(", ".join(f"`{v}`" for v in c.enum))
        if c.minimum is not None or c.maximum is not None:
            lo = "" if c.minimum is None else f"{c.minimum:g}"
            hi = "" if c.maximum is None else f"{c.maximum:g}"
            allowed.append(f"[{lo}, {hi}]" if lo and hi else (f">= {lo}" if lo else f"<= {hi}"))
        if c.required:
            allowed.append("required")
        lines.append(
            f"| `{c.name}` | {c.type} | {c.unit or ''} | {_escape(c.description)} | "
            f"{'; '.join(allowed)} |"
        )
    lines.append("")
    return lines


def codebook(tables: Sequence[Table], *, title: str, preamble: Sequence[str] = ()) -> str:
    lines = [f"# {title}", "", *preamble]
    if preamble:
        lines.append("")
    lines += [
        "Files are UTF-8 CSV with a header row. Types: `string`, `integer`, `number`, "
        "`boolean` (`true`/`false`), `datetime` (ISO 8601, UTC, e.g. "
        "`2026-12-16T14:36:34.123456Z`); an empty cell is a missing value. Game times are "
        "seconds from the trial's start. The same descriptions are in `datapackage.json`.",
        "",
        "| file | one row per |",
        "|---|---|",
    ]
    lines += [f"| `{t.file}` | {t.row} |" for t in tables]
    lines.append("")
    for t in tables:
        lines += column_markdown(t)
    return "\n".join(lines)


__all__ = [
    "Progress",
    "cell",
    "codebook",
    "column_markdown",
    "datapackage",
    "field_schema",
    "iso",
    "table_schema",
    "write_csv",
    "write_json",
]
