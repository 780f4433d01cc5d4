"""``sartrust export``: a study's data as tidy CSV with a Data Package and a codebook.

Exit codes: 0 written; 2 bad input (unknown study, unreadable protocol, no database), one line
on stderr, nothing written.
"""

from __future__ import annotations

import argparse
import json
import sys


def build_parser(command: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sartrust export",
        description="Export a study's data: tidy CSV files, datapackage.json and codebook.md "
        "(or, with --format json, one JSON document per participant).",
    )
    p.add_argument("--db", metavar="URL", help="database URL (default: the server's setting)")
    p.add_argument("--study", metavar="ID", help="the study (protocol name); default: all")
    p.add_argument("--out", metavar="DIR", required=True, help="folder to write (created)")
    p.add_argument("--zip", action="store_true", help="also write DIR.zip")
    p.add_argument("--format", choices=("csv", "json"), default="csv")
    p.add_argument(
        "--protocol",
        metavar="FILE",
        action="append",
        default=[],
        help="the study's protocol file, for the conditions' neutral labels and the answer "
        "scales (repeatable; the default protocol is always known)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sqlalchemy.exc import SQLAlchemyError

    from app.data.db import make_engine
    from app.data.export.run import ExportError, export
    from app.data.export.writers import Progress
    from app.study.protocol import ProtocolError, load_protocol

    url = args.db
    if url is None:
        from app.web.config import Settings

        url = Settings().database_url
    if url.startswith("sqlite:///") and not Path(url.removeprefix("sqlite:///")).exists():
        print(
            f"sartrust export: no database file {url.removeprefix('sqlite:///')}", file=sys.stderr
        )
        return 2
    protocols = {}
    for path in args.protocol:
        try:
            protocol = load_protocol(path)
        except (ProtocolError, OSError) as exc:
            print(f"sartrust export: {exc}", file=sys.stderr)
            return 2
        protocols[protocol.name] = protocol
    engine = make_engine(url)
    try:
        result = export(
            engine,
            args.out,
            study=args.study,
            fmt=args.format,
            make_zip=args.zip,
            protocols=protocols,
            progress=Progress(quiet=args.quiet),
        )
    except ExportError as exc:
        print(f"sartrust export: {exc}", file=sys.stderr)
        return 2
    except SQLAlchemyError as exc:
        print(
            f"sartrust export: cannot read the database: {exc.__class__.__name__}: {exc}",
            file=sys.stderr,
        )
        return 2
    finally:
        engine.dispose()
    summary = {
        "out": str(result.out),
        "participants": result.participants,
        "rows": result.rows,
        "zip": str(result.zip_path) if result.zip_path else None,
    }
    print(json.dumps(summary, indent=1))
    return 0
