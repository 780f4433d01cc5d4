"""The tables the analysis reads: from an export folder (typed by its ``datapackage.json``) or
straight from a database through the export's row builders (the same rows, no files).

Only the small tables are read (participants, trials, surveys, windows, trust): never events.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sqlalchemy import Engine

NEEDED = ("participants", "trials", "surveys", "windows", "trust")
#: read when present: the synthetic participants' latent trust (the plots' ground truth)
OPTIONAL = ("latent_trust",)
#: the study's protocol as stored with it, written into an export of one study
PROTOCOL_FILE = "protocol.yaml"


class AnalysisInputError(Exception):
    """The input cannot be analysed (missing file, not an export, unknown study)."""


class UnknownStudy(AnalysisInputError):
    """The chosen study has no participant in the database."""


DEFAULT_PLAN_SOURCE = "the default protocol's plan (no protocol with the data)"


@dataclass
class StudyTables:
    tables: dict[str, list[dict[str, Any]]]
    source: str  # what was read, for the report
    plan: Any = None  # the study protocol's AnalysisPlan (None: the default protocol's)
    plan_source: str = DEFAULT_PLAN_SOURCE
    running_note: str = ""  # the study was still running at the snapshot: why (else empty)

    def __getitem__(self, name: str) -> list[dict[str, Any]]:
        return self.tables[name]


def _convert(value: str, kind: str) -> Any:
    if value == "":
        return None
    if kind == "integer":
        return int(value)
    if kind == "number":
        return float(value)
    if kind == "boolean":
        return value == "true"
    if kind == "datetime":
        return datetime.fromisoformat(value.replace("Z", "+00:00"))
    return value


def from_export(folder: str | Path) -> StudyTables:
    folder = Path(folder)
    package_file = folder / "datapackage.json"
    if not package_file.is_file():
        raise AnalysisInputError(f"{folder} is not an export folder (no datapackage.json)")
    package = json.loads(package_file.read_text(encoding="utf-8"))
    resources = {r["name"]: r for r in package.get("resources", [])}
    out: dict[str, list[dict[str, Any]]] = {}
    for name in (*NEEDED, *OPTIONAL):
        if name not in resources:
            if name in OPTIONAL:
                continue
            raise AnalysisInputError(f"{package_file}: no resource {name!r}")
        types = {f["name"]: f["type"] for f in resources[name]["schema"]["fields"]}
        path = folder / resources[name]["path"]
        if not path.is_file():
            raise AnalysisInputError(f"{path}: missing")
        with open(path, newline="", encoding="utf-8") as fh:
            out[name] = [
                {k: _convert(v, types.get(k, "string")) for k, v in row.items()}
                for row in csv.DictReader(fh)
            ]
    plan, plan_source = None, DEFAULT_PLAN_SOURCE
    stored = folder / PROTOCOL_FILE
    if stored.is_file():
        from app.study.protocol import ProtocolError, parse_protocol

        try:
            plan = parse_protocol(stored.read_text(encoding="utf-8"), str(stored)).analysis
        except ProtocolError as exc:
            raise AnalysisInputError(f"the export's protocol is not valid: {exc}") from None
        plan_source = f"the analysis plan of {PROTOCOL_FILE} (the study's protocol)"
    state = (package.get("sartrust") or {}).get("state") or {}
    running = str(state.get("note") or "") if state.get("state") == "running" else ""
    return StudyTables(out, str(folder), plan, plan_source, running)


def from_database(
    url: str, *, study: str | None = None, protocols: Mapping[str, Any] | None = None
) -> StudyTables:
    from app.data.db import make_engine

    engine = make_engine(url)
    try:
        return from_engine(engine, study=study, protocols=protocols)
    finally:
        engine.dispose()


def from_engine(
    engine: Engine, *, study: str | None = None, protocols: Mapping[str, Any] | None = None
) -> StudyTables:
    """The analysis tables of `study` (or of every study) from ONE read transaction of the
    database of `engine` (:func:`app.data.export.run.snapshot`); :class:`UnknownStudy` when
    no participant belongs to `study`."""
    from app.data.export import rows
    from app.data.export.columns import TABLES
    from app.data.export.run import BUILDERS, ExportError, check_schema, snapshot, study_infos

    by_name = {t.name: t for t in TABLES}
    with snapshot(engine) as s:
        try:
            check_schema(s)
        except ExportError as exc:
            raise AnalysisInputError(str(exc)) from None
        names = [n for n, _ in rows.studies_in(s)]
        if study is not None and study not in names:
            raise UnknownStudy(
                f"no study {study!r} in the database (studies: {', '.join(names) or 'none'})"
            )
        scope = rows.load_scope(s, study=study, studies=study_infos(protocols))
        from app.data.export.state import export_state

        running = export_state(s, scope).sentence()
        out = {
            name: [
                dict(zip(by_name[name].header, r, strict=True)) for r in BUILDERS[name](s, scope)
            ]
            for name in (*NEEDED, *OPTIONAL)
        }
    shown = engine.url.render_as_string(hide_password=True)
    plan, plan_source = None, DEFAULT_PLAN_SOURCE
    chosen = study if study is not None else (names[0] if len(names) == 1 else None)
    if chosen is not None and protocols and chosen in protocols:
        plan = protocols[chosen].analysis
        plan_source = f"the analysis plan of study {chosen}'s protocol"
    where = shown if study is None else f"{shown} (study {study})"
    return StudyTables(out, where, plan, plan_source, running)


__all__ = [
    "DEFAULT_PLAN_SOURCE",
    "NEEDED",
    "PROTOCOL_FILE",
    "AnalysisInputError",
    "StudyTables",
    "UnknownStudy",
    "from_database",
    "from_engine",
    "from_export",
]
