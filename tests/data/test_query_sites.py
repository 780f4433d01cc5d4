"""Every query is in ``app/data/repositories``: no module elsewhere builds or runs a SQL
statement (the export's builders included).

A query site is a call that runs a statement on a session or connection (``execute``,
``scalar``, ``scalars``, ``query``, ``get(Model, …)``) or an import of SQLAlchemy's statement
builders (``select``, ``insert``, ``update``, ``delete``, ``text``, ``func`` …). Besides the
repositories, only the database plumbing of :data:`PLUMBING` runs statements of its own.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

APP = Path(__file__).resolve().parents[2] / "app"

#: statement builders: importing one outside the repositories is a query site
BUILDERS = frozenset(
    {"select", "insert", "update", "delete", "text", "func", "case", "or_", "and_", "exists",
     "union", "union_all", "literal_column", "tuple_", "distinct"}
)  # fmt: skip
#: methods that run a statement
RUNNERS = frozenset({"execute", "scalar", "scalars", "query", "stream", "stream_scalars"})

#: engine set-up (SQLite pragmas and WAL checkpoints, the writability probe, migration locks,
#: the database clock)
#: and the backup's copy and integrity checks
PLUMBING = frozenset({"app/data/db.py", "app/data/backup.py"})


def query_sites(path: Path) -> list[str]:
    """``line: what`` of every query site in the module at ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("sqlalchemy"):
            for alias in node.names:
                if alias.name in BUILDERS:
                    found.append(f"{node.lineno}: imports {node.module}.{alias.name}")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            name = node.func.attr
            if name in RUNNERS:
                found.append(f"{node.lineno}: {ast.unparse(node.func)}(…)")
            elif (
                name == "get"
                and len(node.args) == 2
                and isinstance(node.args[0], ast.Name)
                and node.args[0].id[:1].isupper()
            ):
                found.append(f"{node.lineno}: {ast.unparse(node.func)}({node.args[0].id}, …)")
    return found


def _modules() -> list[str]:
    return sorted(
        str(p.relative_to(APP.parent))
        for p in APP.rglob("*.py")
        if p.relative_to(APP).parts[:2] != ("data", "repositories")
        and str(p.relative_to(APP.parent)) not in PLUMBING
    )


@pytest.mark.parametrize("module", _modules())
def test_no_query_outside_app_data(module: str) -> None:
    sites = query_sites(APP.parent / module)
    assert not sites, f"{module} queries the database; move it to app/data/repositories:\n" + (
        "\n".join(sites)
    )


def test_the_checker_finds_query_sites(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    module.write_text(
        "from sqlalchemy import select as pick\n"
        "from sqlalchemy.orm import Session\n"
        "def f(s: Session, Trial):\n"
        "    s.get(Trial, 1)\n"
        "    return s.scalars(pick(Trial))\n"
        "def g(d):\n"
        "    return d.get('key', 1)\n",
        encoding="utf-8",
    )
    assert query_sites(module) == [
        "1: imports sqlalchemy.select",
        "4: s.get(Trial, …)",
        "5: s.scalars(…)",
    ]
