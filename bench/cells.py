"""The command line of a bench that runs one validity cell (app.validity.validation.CellSpec)."""

from __future__ import annotations

import argparse


def cell_parser(doc: str | None, generator: str, commands: float) -> argparse.ArgumentParser:
    """A parser with the cell's ``--generator``, ``--commands``, ``--participants`` and
    ``--seed`` (the defaults of ``sartrust validate``'s cells), described by `doc`'s first line."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0] if doc else None)
    ap.add_argument("--generator", default=generator)
    ap.add_argument("--commands", type=float, default=commands)
    ap.add_argument("--participants", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    return ap
