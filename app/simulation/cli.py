"""``sartrust simulate --participants N [--protocol FILE] [--seed S] [--jobs J] --db URL``.

Runs N synthetic participants (docs/participants.md) through the whole study of the protocol
(default: study_protocols/li-zhang-2024-sim.yaml) headless, through the server's own study
code, into the database at URL; then prints a JSON summary: participants, completed, grounding
sources, main-phase success / explosions / duration / commands by condition, by the trial's
mean autonomy and by both, and the wall time. `--trust-source filter|latent|constant[:G]` says
what trust-preserved SA acts on (app.simulation.study). `sartrust export` and `sartrust analyze` read the
database as they read a study with people. A progress bar goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from app.shipped import shipped_dir

SIM_PROTOCOL = shipped_dir("study_protocols") / "li-zhang-2024-sim.yaml"


def build_parser(command: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=f"sartrust {command}", description="simulate a whole study with synthetic participants"
    )
    parser.add_argument("--participants", type=int, required=True, help="how many")
    parser.add_argument(
        "--protocol", default=None, help=f"protocol file or name (default: {SIM_PROTOCOL.name})"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the study (default 0)")
    parser.add_argument("--jobs", type=int, default=1, help="processes (default 1)")
    parser.add_argument("--db", required=True, help="database URL, e.g. sqlite:///sim.sqlite")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_trust_source(parser)
    return parser


def add_trust_source(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--trust-source",
        default="filter",
        metavar="SOURCE",
        help="what trust-preserved SA acts on: filter (default: the live filter), latent (the "
        "synthetic participant's latent trust: the ceiling), constant (the trust reported "
        "after practice: no inference) or constant:G",
    )


def run(args: argparse.Namespace) -> int:
    from app.data.db import make_engine
    from app.simulation.progress import Progress
    from app.simulation.study import parse_trust_source, simulate_study
    from app.simulation.summary import study_summary
    from app.study.protocol import ProtocolError, load_protocol

    if args.participants < 1:
        print("sartrust simulate: --participants must be at least 1", file=sys.stderr)
        return 2
    if args.jobs < 1:
        print("sartrust simulate: --jobs must be at least 1", file=sys.stderr)
        return 2
    try:
        parse_trust_source(args.trust_source)
    except ValueError as exc:
        print(f"sartrust simulate: --trust-source: {exc}", file=sys.stderr)
        return 2
    try:
        protocol = load_protocol(args.protocol if args.protocol is not None else SIM_PROTOCOL)
    except ProtocolError as exc:
        print(f"sartrust simulate: {exc}", file=sys.stderr)
        return 2
    bar = None if args.quiet else Progress(args.participants, "participants")
    started = time.monotonic()
    try:
        simulate_study(
            protocol,
            args.db,
            args.participants,
            seed=args.seed,
            jobs=args.jobs,
            trust_source=args.trust_source,
            progress=(lambda r: bar.step(r.status)) if bar is not None else None,
        )
    except Exception as exc:  # the database refused, a bad URL, ...
        print(f"sartrust simulate: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    wall = time.monotonic() - started
    engine = make_engine(args.db)
    try:
        stored = store_study(engine, protocol.name, args.protocol)
        summary = study_summary(engine, protocol.name)
    finally:
        engine.dispose()
    summary = {
        "study": protocol.name,
        "seed": args.seed,
        "jobs": args.jobs,
        "trust_source": args.trust_source,
        "wall_seconds": round(wall, 1),
        "study_record": stored,
        **summary,
    }
    json.dump(summary, sys.stdout, indent=2)
    print()
    return 0


def store_study(engine: Any, name: str, path: str | None) -> str:
    """Store the protocol with the study (a closed study record of the console's ``studies``),
    so that ``sartrust export`` and ``analyze`` use it without ``--protocol``. A record of that
    name is kept as it is (its stored protocol stands). Returns what happened, in words."""
    import re

    from sqlalchemy.orm import Session

    from app.data.base import utcnow
    from app.data.console_models import StudyStatus
    from app.data.repositories import study_records
    from app.study.protocol import protocol_path

    file = protocol_path(path if path is not None else SIM_PROTOCOL)
    text = file.read_text(encoding="utf-8")
    with Session(engine) as s, s.begin():
        row = study_records.study_by_name(s, name)
        if row is not None:
            same = row.protocol_text == text
            return "kept (" + ("same protocol)" if same else "its stored protocol differs)")
        base = re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")[:60] or "study"
        slug, n = base, 1
        while study_records.study_by_slug(s, slug) is not None:
            n += 1
            slug = f"{base}-{n}"
        now = utcnow()
        study_records.insert_study(
            s, slug=slug, name=name, protocol_text=text, protocol_source=file.name[:255],
            status=StudyStatus.CLOSED, created_by="sartrust simulate", at=now,
        )  # fmt: skip
    return "created (closed), protocol stored"


__all__ = ["SIM_PROTOCOL", "add_trust_source", "build_parser", "run", "store_study"]
