"""Every query and every write is in ``app/data/repositories``: no module elsewhere builds or
runs a SQL statement (the export's builders included) or hands ORM rows to a session.

A query site is a call that runs a statement on a session or connection (``execute``,
``scalar``, ``scalars``, ``query``, ``get(Model, …)``) or an import of SQLAlchemy's statement
builders (``select``, ``insert``, ``update``, ``delete``, ``text``, ``func`` …). A write site is
a session's ``add``, ``add_all``, ``delete`` or ``merge``: a call of one of those on a name the
module binds to a session (a parameter annotated ``Session``, a ``with … as`` name of a
session or transaction, an assignment from ``Session(…)`` or a session factory) or on one of the
usual names of a session (:data:`SESSION_NAMES`). Besides the repositories, only the database
plumbing of :data:`PLUMBING` runs statements of its own.

Setting attributes on loaded rows is not found here (a row looks like any object to the AST);
those writes are in the repositories too, by the same rule.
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

#: what a session writes with: called on a session outside the repositories, a write site
WRITERS = frozenset({"add", "add_all", "delete", "merge"})
#: the names the application gives its sessions
SESSION_NAMES = frozenset({"s", "session", "sess", "db_session"})

#: engine set-up (SQLite pragmas and WAL checkpoints, the writability probe, migration locks,
#: the database clock)
#: and the backup's copy and integrity checks
PLUMBING = frozenset({"app/data/db.py", "app/data/backup.py"})


def _is_session_expr(node: ast.expr) -> bool:
    """``Session(…)``, ``….sessions()``, ``….begin()``, ``session_factory(…)()`` and the like:
    an expression that makes a session or a transaction of one."""
    text = ast.unparse(node)
    return "Session" in text or "session" in text or text.endswith(".begin()")


def session_names(tree: ast.AST) -> set[str]:
    """The names the module binds to a session (besides :data:`SESSION_NAMES`)."""
    names = set(SESSION_NAMES)
    for node in ast.walk(tree):
        if isinstance(node, ast.arg) and node.annotation is not None:
            if "Session" in ast.unparse(node.annotation):
                names.add(node.arg)
        elif isinstance(node, ast.withitem) and isinstance(node.optional_vars, ast.Name):
            if _is_session_expr(node.context_expr):
                names.add(node.optional_vars.id)
        elif (
            isinstance(node, ast.Assign)
            and isinstance(node.value, ast.Call)
            and _is_session_expr(node.value.func)
        ):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
    return names


def _receiver(node: ast.expr) -> str | None:
    """The name a method is called on: ``s`` of ``s.add``, ``session`` of ``self.session.add``."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return None


def query_sites(path: Path) -> list[str]:
    """``line: what`` of every query and write site in the module at ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    sessions = session_names(tree)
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
            elif name in WRITERS and _receiver(node.func.value) in sessions:
                found.append(f"{node.lineno}: {ast.unparse(node.func)}(…) writes")
            elif (
                name == "get"
                and len(node.args) == 2
                and isinstance(node.args[0], ast.Name)
                and node.args[0].id[:1].isupper()
            ):
                found.append(f"{node.lineno}: {ast.unparse(node.func)}({node.args[0].id}, …)")
    return sorted(found, key=lambda site: int(site.split(":")[0]))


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
    assert not sites, (
        f"{module} queries or writes the database; move it to app/data/repositories:\n"
        + ("\n".join(sites))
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


def test_the_checker_finds_write_sites(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    module.write_text(
        "from sqlalchemy.orm import Session\n"
        "def f(conn: Session, row, seen: set):\n"
        "    conn.add(row)\n"
        "    seen.add(row)\n"
        "def g(factory, rows, out):\n"
        "    with factory.begin() as tx:\n"
        "        tx.add_all(rows)\n"
        "    with open('f') as fh:\n"
        "        fh.add(rows)\n"
        "    s = Session()\n"
        "    s.merge(rows)\n"
        "    self.session.delete(rows)\n"
        "    out.add(rows)\n",
        encoding="utf-8",
    )
    assert query_sites(module) == [
        "3: conn.add(…) writes",
        "7: tx.add_all(…) writes",
        "11: s.merge(…) writes",
        "12: self.session.delete(…) writes",
    ]
