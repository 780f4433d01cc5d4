"""The type check of static/js (``tsc -p tsconfig.json``, run by scripts/test.sh) covers every
script of the pages, and the uPlot types it checks the console against are the vendored uPlot's."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from tests.client.conftest import ROOT


def test_every_script_of_static_js_is_type_checked(tsc: Path) -> None:
    listed = subprocess.run(
        [str(tsc), "-p", "tsconfig.json", "--listFilesOnly"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout.splitlines()
    checked = {Path(line).resolve() for line in listed if "node_modules" not in line}
    scripts = {p.resolve() for p in (ROOT / "static" / "js").rglob("*.js")}
    assert scripts, "no scripts found"
    assert scripts - checked == set()


def test_the_uplot_types_are_those_of_the_vendored_uplot(tsc: Path) -> None:
    vendored = ROOT / "static" / "vendor" / "uplot"
    package = ROOT / "node_modules" / "uplot"
    version = json.loads((package / "package.json").read_text())["version"]
    assert f"uPlot {version} " in (vendored / "README.md").read_text()
    for name in ("uPlot.iife.min.js", "uPlot.min.css"):
        assert (vendored / name).read_bytes() == (package / "dist" / name).read_bytes(), name
