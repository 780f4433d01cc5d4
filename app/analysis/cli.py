"""``sartrust export`` and ``sartrust analyze`` (heavy imports happen inside ``run``).

- ``export``: a study's data as tidy CSV files with ``datapackage.json`` and ``codebook.md``
  (or, with ``--format json``, one JSON document per participant);
- ``analyze``: SPEC §5's analysis of an export folder or a database: ``report.html``,
  ``results.json``, ``results.csv``.

Both know a study's protocol (for the conditions' neutral labels and the answer scales): the
default protocol, the protocol stored with each study record (the console's ``studies``
table), and ``--protocol FILE``. ``--study`` takes a study's name (``study_participants.study``),
or a study record's slug or id. Exit codes: 0 written; 2 bad input
(unknown study, no database file, not an export folder, unreadable protocol), one line on
stderr and nothing written.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def build_parser(command: str) -> argparse.ArgumentParser:
    if command == "export":
        p = argparse.ArgumentParser(
            prog="sartrust export",
            description="Export a study's data: tidy CSV files, datapackage.json and "
            "codebook.md (or, with --format json, one JSON document per participant).",
        )
        p.add_argument("--db", metavar="URL", help="database URL (default: the server's setting)")
        p.add_argument("--study", metavar="ID", help="the study (protocol name); default: all")
        p.add_argument("--out", metavar="DIR", required=True, help="folder to write (created)")
        p.add_argument("--zip", action="store_true", help="also write DIR.zip")
        p.add_argument("--format", choices=("csv", "json"), default="csv")
        p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    elif command == "analyze":
        p = argparse.ArgumentParser(
            prog="sartrust analyze",
            description="The paper's analysis (SPEC §5): report.html with plots, results.json, "
            "results.csv.",
        )
        p.add_argument("export", nargs="?", metavar="EXPORT_DIR", help="a `sartrust export` folder")
        p.add_argument("--db", metavar="URL", help="read the database instead of an export folder")
        p.add_argument("--study", metavar="ID", help="the study (with --db); default: all")
        p.add_argument("--out", metavar="DIR", required=True, help="folder to write (created)")
    else:
        raise ValueError(f"app.analysis.cli serves export and analyze, not {command!r}")
    p.add_argument(
        "--protocol", metavar="FILE", action="append", default=[],
        help="the study's protocol file, for the conditions' neutral labels and the answer "
        "scales (repeatable; the default protocol is always known)",
    )  # fmt: skip
    return p


class BadInput(Exception):
    pass


def _protocols(paths: list[str], url: str | None = None) -> dict[str, Any]:
    """{study name: Protocol}: the default protocol, the protocols stored with the studies of
    the database at `url` (the console's ``studies`` table, where it exists), and `paths`."""
    return {name: p for name, (p, _) in _protocols_and_texts(paths, url).items()}


def _protocols_and_texts(paths: list[str], url: str | None = None) -> dict[str, tuple[Any, str]]:
    """{study name: (Protocol, its text)}, as :func:`_protocols`; `paths` win over the stored
    protocols, which win over the default."""
    from app.study.protocol import (
        ProtocolError,
        default_protocol,
        load_protocol,
        parse_protocol,
        protocol_path,
    )

    default = default_protocol()
    out: dict[str, tuple[Any, str]] = {
        default.name: (default, protocol_path(None).read_text(encoding="utf-8"))
    }
    for name, text, source in _stored_studies(url):
        try:
            out[name] = (parse_protocol(text, source or name), text)
        except ProtocolError as exc:
            print(
                f"sartrust: study {name}: its stored protocol is not valid ({exc})", file=sys.stderr
            )
    for path in paths:
        try:
            protocol = load_protocol(path)
            text = protocol_path(path).read_text(encoding="utf-8")
        except (ProtocolError, OSError) as exc:
            raise BadInput(str(exc)) from None
        out[protocol.name] = (protocol, text)
    return out


def _stored_studies(url: str | None) -> list[tuple[str, str, str | None]]:
    """(name, protocol text, source) of every study record; none without a ``studies`` table."""
    if url is None:
        return []
    from app.data.db import make_engine
    from app.data.repositories.study_records import stored_protocols

    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            return [(p.name, p.text, p.source) for p in stored_protocols(conn)]
    finally:
        engine.dispose()


def _study_name(url: str, study: str | None) -> str | None:
    """A study record's name from its name, slug or id (the console's ``studies``); as given
    when there is no such record."""
    if study is None:
        return None
    from app.data.db import make_engine
    from app.data.repositories.study_records import study_keys

    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            keys = study_keys(conn)
    finally:
        engine.dispose()
    for key in keys or ():
        if study in (key.name, key.slug, str(key.id)):
            return key.name
    return study


def _database(url: str | None) -> str:
    from pathlib import Path

    if url is None:
        from app.web.config import Settings

        url = Settings().database_url
    if url.startswith("sqlite:///") and not Path(url.removeprefix("sqlite:///")).exists():
        raise BadInput(f"no database file {url.removeprefix('sqlite:///')}")
    return url


def run(args: argparse.Namespace) -> int:
    try:
        return _export(args) if args.command == "export" else _analyze(args)
    except BadInput as exc:
        print(f"sartrust {args.command}: {exc}", file=sys.stderr)
        return 2


def _export(args: argparse.Namespace) -> int:
    from sqlalchemy.exc import SQLAlchemyError

    from app.data.db import make_engine
    from app.data.export.run import ExportError, export
    from app.data.export.writers import Progress

    url = _database(args.db)
    known = _protocols_and_texts(args.protocol, url)
    engine = make_engine(url)
    try:
        result = export(
            engine,
            args.out,
            study=_study_name(url, args.study),
            fmt=args.format,
            make_zip=args.zip,
            protocols={n: p for n, (p, _) in known.items()},
            protocol_texts={n: t for n, (_, t) in known.items()},
            progress=Progress(quiet=args.quiet),
        )
    except ExportError as exc:
        raise BadInput(str(exc)) from None
    except SQLAlchemyError as exc:
        raise BadInput(f"cannot read the database: {exc.__class__.__name__}: {exc}") from None
    finally:
        engine.dispose()
    state = result.state
    summary = {
        "out": str(result.out),
        "participants": result.participants,
        "rows": result.rows,
        "zip": str(result.zip_path) if result.zip_path else None,
        "state": state.state if state is not None else None,
        "protocol": str(result.protocol_file) if result.protocol_file else None,
    }
    if state is not None and state.running:
        summary["warning"] = state.sentence()
        print(f"sartrust export: warning: {state.sentence()}", file=sys.stderr)
    if result.notes:
        summary["notes"] = list(result.notes)
        for note in result.notes:
            print(f"sartrust export: note: {note}", file=sys.stderr)
    print(json.dumps(summary, indent=1))
    return 0


def _analyze(args: argparse.Namespace) -> int:
    from pathlib import Path

    from app.analysis.data import AnalysisInputError, from_database, from_export
    from app.analysis.report import analyse_and_draw, write_report

    if (args.export is None) == (args.db is None):
        raise BadInput("give an EXPORT_DIR or --db URL (one of them)")
    try:
        if args.export is not None:
            if args.study:
                raise BadInput("--study goes with --db (an export folder is one selection already)")
            data = from_export(args.export)
        else:
            url = _database(args.db)
            data = from_database(
                url, study=_study_name(url, args.study), protocols=_protocols(args.protocol, url)
            )
    except AnalysisInputError as exc:
        raise BadInput(str(exc)) from None
    results, drawn = analyse_and_draw(data)
    report = write_report(data, results, Path(args.out), drawn)
    summary = {
        "report": str(report),
        "partial": data.running_note or None,
        "participants": len(results.analysed),
        "left_out": len(results.left_out),
        "notes": results.notes,
    }
    print(json.dumps(summary, indent=1))
    return 0
