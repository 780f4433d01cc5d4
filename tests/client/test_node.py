"""The client's unit tests (tests/js/*.test.js, ``node --test``) over the pure modules of
static/js, run with the server's own values (app/web/client.py) in place of the page's."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

from app.web.client import server_values_json
from tests.client.conftest import ROOT


def test_the_client_unit_tests_pass(node: str, tmp_path: Path) -> None:
    values = tmp_path / "server_values.json"
    values.write_text(json.dumps(server_values_json()))
    files = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "tests" / "js").glob("*.test.js"))
    assert files
    run = subprocess.run(
        [node, "--test", *files],
        cwd=ROOT,
        env={**os.environ, "SARTRUST_SERVER_VALUES": str(values)},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    counts = dict(
        line[2:].split(" ", 1)
        for line in run.stdout.splitlines()
        if line.startswith("# ") and line[2:].split(" ")[0] in ("tests", "pass", "fail")
    )
    assert int(counts["fail"]) == 0 and int(counts["pass"]) == int(counts["tests"]) >= 19
