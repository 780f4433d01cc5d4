"""The fuzz bench at a bounded size, in the suite (seeded): schemathesis over the OpenAPI schema
(anonymous, then logged in as an experimenter) and hypothesis-generated messages over real
websockets, against a real server process on SQLite. No 5xx, no row changed by a refused
request, no dead trial. The longer runs: ``python -m bench.fuzz`` (docs/security.md)."""

from __future__ import annotations

import pytest

from bench import fuzz

pytestmark = pytest.mark.slow


def test_generated_requests_and_messages_break_nothing(tmp_path):
    db_url = f"sqlite:///{tmp_path / 'fuzz.sqlite'}"
    report = fuzz.run(db_url, examples=3, messages=150, seed=20261216, trials=2,
                      log=tmp_path / "server.log")  # fmt: skip
    print("\n".join(report.lines()))
    assert report.requests > 60 and report.messages >= 150
    assert report.by_class["4xx"] > 0 and report.by_class["2xx"] > 0  # both kinds were reached
    assert report.server_errors == []
    assert report.changed_rows == []
    assert report.dead_trials == []
