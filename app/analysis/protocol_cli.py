"""``sartrust protocol``: write a starter, check a protocol file, write its pre-registration.

- ``sartrust protocol new NAME [--out FILE]``: a commented starter protocol
  (``app.study.protocol.starter``), never over an existing file;
- ``sartrust protocol list``: the shipped protocols (installed with the package);

- ``sartrust protocol check FILE``: every problem of the file, one ``file:line: reason`` per
  line (exit 2), or ``FILE: valid`` (exit 0);
- ``sartrust protocol plan FILE [--out PLAN.md]``: the pre-registration document (OSF's
  Preregistration template) from the protocol's analysis plan and design, on stdout or into
  the file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def build_parser(command: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sartrust protocol",
        description="Write a starter protocol, check a study protocol file, or write its "
        "pre-registration document.",
    )
    sub = p.add_subparsers(dest="action", required=True)
    new = sub.add_parser("new", help="write a commented starter protocol NAME.yaml")
    new.add_argument("name", help="the protocol's (study's) name, e.g. pilot-2027-03")
    new.add_argument("--out", default=None, help="file to write (default: NAME.yaml here)")
    sub.add_parser("list", help="the shipped protocols")
    check = sub.add_parser("check", help="list every problem of a protocol file")
    check.add_argument("file", metavar="FILE")
    plan = sub.add_parser(
        "plan", help="write the pre-registration (OSF Preregistration template) of a protocol"
    )
    plan.add_argument("file", metavar="FILE")
    plan.add_argument("--out", metavar="PLAN.md", help="write here instead of stdout")
    return p


def run(args: argparse.Namespace) -> int:
    from app.study.protocol import PROTOCOL_DIR, ProtocolError, load_protocol

    if args.action == "new":
        from app.study.protocol.starter import write_starter

        return write_starter(args.name, args.out)
    if args.action == "list":
        for path in sorted(PROTOCOL_DIR.glob("*.yaml")):
            print(path.stem)
        return 0

    try:
        protocol = load_protocol(args.file)
    except ProtocolError as exc:
        for problem in getattr(exc, "problems", None) or [str(exc)]:
            print(problem, file=sys.stderr)
        return 2
    if args.action == "check":
        print(f"{args.file}: valid (study {protocol.name})")
        return 0
    from app.analysis.prereg import preregistration

    text = preregistration(protocol, source=Path(args.file).name)
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
        print(args.out)
    else:
        sys.stdout.write(text)
    return 0
