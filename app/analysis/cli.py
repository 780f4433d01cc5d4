"""``sartrust analyze``: SPEC §5's analysis of an export folder or a database.

Exit codes: 0 written; 2 bad input (not an export folder, unknown study, no database file).
"""

from __future__ import annotations

import argparse
import json
import sys


def build_parser(command: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sartrust analyze",
        description="The paper's analysis (SPEC §5): report.html with plots, results.json, "
        "results.csv.",
    )
    p.add_argument("export", nargs="?", metavar="EXPORT_DIR", help="a `sartrust export` folder")
    p.add_argument("--db", metavar="URL", help="read the database instead of an export folder")
    p.add_argument("--study", metavar="ID", help="the study (with --db); default: all")
    p.add_argument(
        "--protocol", metavar="FILE", action="append", default=[],
        help="the study's protocol (with --db), for the conditions' labels",
    )  # fmt: skip
    p.add_argument("--out", metavar="DIR", required=True, help="folder to write (created)")
    return p


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from app.analysis.data import AnalysisInputError, from_database, from_export
    from app.analysis.report import write_report
    from app.analysis.study import analyse

    if (args.export is None) == (args.db is None):
        print("sartrust analyze: give an EXPORT_DIR or --db URL (one of them)", file=sys.stderr)
        return 2
    try:
        if args.export is not None:
            if args.study:
                print(
                    "sartrust analyze: --study goes with --db (an export is one selection already)",
                    file=sys.stderr,
                )
                return 2
            data = from_export(args.export)
        else:
            if (
                args.db.startswith("sqlite:///")
                and not Path(args.db.removeprefix("sqlite:///")).exists()
            ):
                print(
                    f"sartrust analyze: no database file {args.db.removeprefix('sqlite:///')}",
                    file=sys.stderr,
                )
                return 2
            from app.study.protocol import ProtocolError, load_protocol

            protocols = {}
            for path in args.protocol:
                try:
                    protocol = load_protocol(path)
                except (ProtocolError, OSError) as exc:
                    print(f"sartrust analyze: {exc}", file=sys.stderr)
                    return 2
                protocols[protocol.name] = protocol
            data = from_database(args.db, study=args.study, protocols=protocols)
    except AnalysisInputError as exc:
        print(f"sartrust analyze: {exc}", file=sys.stderr)
        return 2
    results = analyse(data)
    report = write_report(data, results, Path(args.out))
    print(
        json.dumps(
            {
                "report": str(report),
                "participants": len(results.analysed),
                "left_out": len(results.left_out),
                "notes": results.notes,
            },
            indent=1,
        )
    )
    return 0
