"""The files shipped beside the code: page templates, static files, migrations, protocols.

They sit at the top of the source tree (``templates/``, ``static/``, ``migrations/``,
``study_protocols/``) and are mapped into the package as ``app.templates``, ``app.static``,
``app.migrations`` and ``app.study_protocols`` (``setup.py``), so one lookup through
:mod:`importlib.resources` finds them in an installed wheel or sdist and in an editable
checkout alike: no path is computed from where a source file happens to lie.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

#: the folders mapped into the package (setup.py reads this tuple too)
SHIPPED = ("templates", "static", "migrations", "study_protocols")


class MissingFiles(RuntimeError):
    """The installed package lacks its shipped files (a broken or stale install)."""


def shipped_dir(name: str) -> Path:
    """The folder of shipped files ``name`` (one of :data:`SHIPPED`) as a filesystem path."""
    if name not in SHIPPED:
        raise ValueError(f"no shipped folder {name!r} (one of {', '.join(SHIPPED)})")
    try:
        root = files(f"app.{name}")
    except ModuleNotFoundError:
        raise MissingFiles(
            f"the package's {name}/ files are not installed (package app.{name} is missing); "
            "reinstall it: pip install . (or, in a checkout, bash scripts/setup.sh --reinstall)"
        ) from None
    return Path(str(root))


__all__ = ["SHIPPED", "MissingFiles", "shipped_dir"]
