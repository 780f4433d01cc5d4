"""Export a study: every file of :data:`app.data.export.columns.TABLES` from one snapshot.

:func:`snapshot` (:func:`app.data.repositories.exports.snapshot`) opens ONE read transaction
(SQLite: ``BEGIN`` then a first read fixes the WAL snapshot; PostgreSQL: ``REPEATABLE READ, READ
ONLY``), so an export taken while trials run is consistent: every count and every row is of the
same instant. Every read is a function of the export's repositories; the row builders turn what
they read into rows.
"""

from __future__ import annotations

import shutil
import zipfile
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.orm import Session

from app.data.export import rows
from app.data.export.columns import TABLES, Table
from app.data.export.rows import Scope, StudyInfo
from app.data.export.state import ExportState, export_state
from app.data.export.writers import Progress, codebook, datapackage, write_csv, write_json
from app.data.repositories import exports
from app.data.repositories.exports import snapshot

#: table -> its row builder (participants_wide is added per scope: its columns vary)
BUILDERS: dict[str, Callable[[Session, Scope], Iterator[tuple]]] = {
    "participants": rows.participant_rows,
    "pages": rows.page_rows,
    "trials": rows.trial_rows,
    "events": rows.event_rows,
    "inputs": rows.input_rows,
    "game_events": rows.game_event_rows,
    "windows": rows.window_rows,
    "latent_trust": rows.latent_rows,
    "autonomy": rows.autonomy_rows,
    "outcomes": rows.outcome_rows,
    "exposures": rows.exposure_rows,
    "surveys": rows.survey_rows,
    "fits": rows.fit_rows,
    "trust": rows.trust_rows,
    "console_actions": rows.console_action_rows,
    "interactions": rows.interaction_rows,
    "visitor_outcomes": rows.visitor_rows,
}


BY_TABLE = {t.name: t for t in TABLES}


class ExportError(Exception):
    """A request the export cannot honour (unknown study, ...); nothing was written."""


class NoSuchStudy(ExportError):
    """The chosen study has no participant in the database."""


def study_infos(protocols: Mapping[str, Any] | None = None) -> dict[str, StudyInfo]:
    """Labels and scales per study name, from protocols (``{name: Protocol}``)."""
    return {name: StudyInfo.from_protocol(p) for name, p in (protocols or {}).items()}


def check_schema(s: Session) -> None:
    """ExportError unless every table the export reads exists (an older schema lacks some)."""
    from sqlalchemy import inspect

    from app.data.schema import metadata

    present = set(inspect(s.connection()).get_table_names())
    missing = sorted(set(metadata.tables) - present)
    if missing:
        raise ExportError(
            f"the database lacks the table(s) {', '.join(missing)}: it has an older schema; "
            "run `sartrust db upgrade --db URL` first"
        )


@dataclass
class ExportResult:
    out: Path
    rows: dict[str, int]
    participants: int
    studies: list[str]
    zip_path: Path | None = None
    state: ExportState | None = None
    protocol_file: Path | None = None  # protocol.yaml: the exported study's protocol
    notes: list[str] = field(default_factory=list)  # what a file could not hold (codebook too)


#: the exported study's protocol, as stored with it (``sartrust analyze`` reads its plan)
PROTOCOL_FILE = "protocol.yaml"


def export(
    engine: Engine,
    out: str | Path,
    *,
    study: str | None = None,
    fmt: str = "csv",
    make_zip: bool = False,
    protocols: Mapping[str, Any] | None = None,
    protocol_texts: Mapping[str, str] | None = None,
    progress: Progress | None = None,
) -> ExportResult:
    """Write the export of `study` (or of every study) into the folder `out`.

    With one study (chosen, or the only one), its protocol is written as ``protocol.yaml``:
    the text of `protocol_texts` for it, else the one stored with its study record."""
    if fmt not in ("csv", "json"):
        raise ExportError(f"unknown format {fmt!r} (csv or json)")
    out = Path(out)
    progress = progress or Progress(quiet=True)
    with snapshot(engine) as s:
        check_schema(s)
        known = rows.studies_in(s)
        names = [n for n, _ in known]
        if study is not None and study not in names:
            listed = ", ".join(f"{n} ({k} participants)" for n, k in known) or "none"
            raise NoSuchStudy(f"no study {study!r} in the database (studies: {listed})")
        scope = rows.load_scope(s, study=study, studies=study_infos(protocols))
        state = export_state(s, scope)
        only = study if study is not None else (names[0] if len(names) == 1 else None)
        protocol_text = None
        if only is not None:
            protocol_text = (protocol_texts or {}).get(only) or exports.stored_protocol(s, only)
        out.mkdir(parents=True, exist_ok=True)
        wide = rows.scope_wide_table(scope)
        tables: list[Table] = [*TABLES, wide]
        counts: dict[str, int] = {}
        if fmt == "csv":
            for table in tables:
                builder = BUILDERS.get(table.name, rows.wide_rows)
                total = scope.total(table.name) if table.name in scope.counts else None
                counts[table.name] = write_csv(
                    out / table.file, table, builder(s, scope), total=total, progress=progress
                )
            title = f"SARTrust export: {study or ', '.join(names) or 'no study'}"
            package = datapackage(tables, name=_package_name(study), title=title)
            package["sartrust"] = {"state": state.to_dict(), "protocol": (
                PROTOCOL_FILE if protocol_text is not None else None
            )}  # fmt: skip
            write_json(out / "datapackage.json", package)
        else:
            counts = write_bundle(s, scope, out, tables, progress)
            actions = BY_TABLE["console_actions"]
            got = [
                dict(zip(actions.header, r, strict=True))
                for r in rows.console_action_rows(s, scope)
            ]
            counts["console_actions"] = len(got)
            write_json(out / "console_actions.json", got)
            write_json(out / "export.json", {"state": state.to_dict(), "protocol": (
                PROTOCOL_FILE if protocol_text is not None else None
            )})  # fmt: skip
        (out / "codebook.md").write_text(
            codebook(
                tables,
                title=f"Codebook: {study or ', '.join(names) or 'no study'}",
                preamble=[
                    f"{len(scope.participants)} participants, {len(scope.trials)} games. "
                    "Generated by `sartrust export` from the column descriptions of "
                    "`app/data/export/columns.py`, as is `datapackage.json`.",
                    *([f"**Warning: {state.sentence()}.**"] if state.running else []),
                    *(
                        [f"`{PROTOCOL_FILE}`: the study's protocol as stored with it."]
                        if protocol_text is not None
                        else []
                    ),
                    *(f"**Note: {note}.**" for note in scope.notes),
                ],
            ),
            encoding="utf-8",
        )
        protocol_path = None
        if protocol_text is not None:
            protocol_path = out / PROTOCOL_FILE
            protocol_path.write_text(protocol_text, encoding="utf-8")
    zip_path = zip_folder(out) if make_zip else None
    return ExportResult(
        out, counts, len(scope.participants), names, zip_path, state, protocol_path, scope.notes
    )


def _package_name(study: str | None) -> str:
    base = (study or "sartrust-export").lower()
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "-" for ch in base)
    return safe or "sartrust-export"


def write_bundle(
    s: Session, scope: Scope, out: Path, tables: list[Table], progress: Progress
) -> dict[str, int]:
    """One nested JSON document per participant: participants/CODE.json."""
    folder = out / "participants"
    folder.mkdir(exist_ok=True)
    by_name = {t.name: t for t in tables}
    counts = {t.name: 0 for t in tables}
    per_trial = (
        "events", "inputs", "game_events", "windows", "latent_trust", "autonomy", "outcomes",
        "exposures", "trust",
    )  # fmt: skip
    for n, p in enumerate(scope.participants, start=1):
        one = scope.only(p.code)

        def records(name: str, one: Scope = one) -> list[dict[str, Any]]:
            table = by_name[name]
            builder = BUILDERS.get(name, rows.wide_rows)
            got = [dict(zip(table.header, r, strict=True)) for r in builder(s, one)]
            counts[name] += len(got)
            return got

        doc: dict[str, Any] = records("participants")[0]
        wide = records("participants_wide")
        doc["wide"] = wide[0] if wide else None
        for name in ("pages", "surveys", "fits"):
            doc[name] = [_drop(r, "participant") for r in records(name)]
        nested: dict[str, dict[int, list[dict[str, Any]]]] = {}
        for name in per_trial:
            for r in records(name):
                nested.setdefault(name, {}).setdefault(r["trial"], []).append(
                    _drop(r, "trial", "participant")
                )
        doc["trials"] = []
        for r in records("trials"):
            trial = _drop(r, "participant")
            for name in per_trial:
                trial[name] = nested.get(name, {}).get(r["trial"], [])
            doc["trials"].append(trial)
        write_json(folder / f"{p.code}.json", doc)
        progress.update("participants/*.json", n, len(scope.participants))
    progress.update(
        "participants/*.json", len(scope.participants), len(scope.participants), final=True
    )
    return counts


def _drop(record: dict[str, Any], *keys: str) -> dict[str, Any]:
    return {k: v for k, v in record.items() if k not in keys}


def zip_folder(folder: Path) -> Path:
    """``FOLDER.zip`` of the folder's files, byte-identical for identical files."""
    target = folder.with_suffix(".zip")
    files = sorted(p for p in folder.rglob("*") if p.is_file())
    with zipfile.ZipFile(target, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for path in files:
            info = zipfile.ZipInfo(
                str(Path(folder.name) / path.relative_to(folder)), (1980, 1, 1, 0, 0, 0)
            )
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            with open(path, "rb") as src, z.open(info, "w") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
    return target


__all__ = [
    "BUILDERS",
    "PROTOCOL_FILE",
    "ExportError",
    "ExportResult",
    "NoSuchStudy",
    "check_schema",
    "export",
    "snapshot",
    "study_infos",
    "zip_folder",
]
