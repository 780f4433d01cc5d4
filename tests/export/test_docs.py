"""docs/data.md: the file reference is current, its queries and its pandas code run."""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path

import pytest

from app.data.export import docs
from tests.export.conftest import REPO, Study

DATA_MD = REPO / "docs" / "data.md"
STUDY_MD = REPO / "docs" / "study.md"


def blocks(path: Path, language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", path.read_text(), flags=re.S)


def test_the_file_reference_is_generated_from_the_column_descriptions():
    text = DATA_MD.read_text()
    assert docs.updated(text) == text, "run: python -m app.data.export.docs"
    for table in docs.TABLES:
        assert f"### `{table.file}`" in text
        for column in table.columns:
            assert f"| `{column.name}` |" in text


@pytest.mark.slow
@pytest.mark.parametrize("page", [DATA_MD, STUDY_MD], ids=["data.md", "study.md"])
def test_the_sample_queries_run_in_sqlite(study: Study, page: Path):
    queries = blocks(page, "sql")
    assert queries
    with sqlite3.connect(study.server.db) as con:
        for q in queries:
            assert con.execute(q).fetchall(), q


@pytest.mark.slow
def test_the_pandas_snippet_runs_on_an_export(study: Study, tmp_path: Path, monkeypatch):
    (code,) = [b for b in blocks(DATA_MD, "python") if "def load" in b]
    code = code.replace('Path("pilot-export")', f"Path({str(study.out)!r})")
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(code, "docs/data.md", "exec"), scope)
    assert len(scope["per_condition"]) > 0
    assert str(scope["trials"]["success"].dtype) == "boolean"
    assert (tmp_path / "practice-events.csv").is_file()
    # the per-condition cut: the participant's games of that condition, every column kept
    import csv

    with open(study.out / "trials.csv", newline="") as f:
        every = list(csv.DictReader(f))
    code, condition = scope["code"], scope["condition"]
    games = [r for r in every if r["participant"] == code and r["condition"] == condition]
    assert games and condition
    with open(tmp_path / "condition-trials.csv", newline="") as f:
        assert list(csv.DictReader(f)) == games
    for name in ("events", "outcomes", "exposures"):
        with open(tmp_path / f"condition-{name}.csv", newline="") as f:
            assert {r["trial"] for r in csv.DictReader(f)} <= {g["trial"] for g in games}
    assert (tmp_path / "condition-report.csv").read_text().startswith("receiver,trust\n")
