"""One read transaction: rows written while an export runs are not half in it."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from app.data.db import make_engine, upgrade
from app.data.export import rows
from app.data.export.run import export, snapshot
from tests.export.synthetic import add_events, add_participant, add_trial


@pytest.fixture
def url(migrated_database: str) -> str:
    """A migrated empty database: a SQLite file, then a database of the throwaway PostgreSQL
    cluster (tests/pg.py), each a copy of one migrated once (``tests/conftest.py``)."""
    return migrated_database


def test_rows_committed_after_the_snapshot_began_are_not_seen(url: str):
    engine = make_engine(url)
    try:
        pid = add_participant(engine, 1)
        trial = add_trial(engine, pid, 1, n_events=50, seed=1)
        with snapshot(engine) as s:
            scope = rows.load_scope(s)
            # another connection commits 30 more events and a second trial meanwhile
            add_events(engine, trial, np.full(30, 299.0), np.random.default_rng(2))
            add_trial(engine, pid, 2, n_events=10, seed=3)
            events = list(rows.event_rows(s, scope))
            trials = list(rows.trial_rows(s, rows.load_scope(s)))
        assert len(events) == 50
        assert [t[0] for t in trials] == [trial]
        with snapshot(engine) as s:
            assert len(list(rows.event_rows(s, rows.load_scope(s)))) == 90
    finally:
        engine.dispose()


def test_an_export_during_writes_is_consistent(url: str, tmp_path: Path):
    """A writer keeps committing events while exports run: in every export, each trial's
    `events` count in trials.csv equals its rows in events.csv."""
    engine = make_engine(url)
    try:
        pid = add_participant(engine, 1)
        trial_ids = [add_trial(engine, pid, i, n_events=200, seed=i) for i in (1, 2, 3)]
        stop = threading.Event()
        rng = np.random.default_rng(9)

        def write() -> None:
            while not stop.is_set():
                for t in trial_ids:
                    add_events(engine, t, np.full(25, 299.9), rng)

        writer = threading.Thread(target=write)
        writer.start()
        try:
            seen = []
            for k in range(4):
                out = tmp_path / f"out{k}"
                export(engine, out)
                trials = pd.read_csv(out / "trials.csv").set_index("trial")["events"]
                events = pd.read_csv(out / "events.csv").groupby("trial").size()
                assert trials.to_dict() == events.reindex(trials.index, fill_value=0).to_dict()
                seen.append(int(trials.sum()))
        finally:
            stop.set()
            writer.join()
        assert seen == sorted(seen) and seen[-1] > seen[0]  # the writer really ran meanwhile
    finally:
        engine.dispose()


def test_a_database_with_an_older_schema_is_refused_with_the_remedy(tmp_path: Path, capsys):
    from app.cli import main

    url = f"sqlite:///{tmp_path}/old.sqlite"
    upgrade(url, "0002")
    out = tmp_path / "out"
    assert main(["export", "--db", url, "--out", str(out), "--quiet"]) == 2
    assert "run `sartrust db upgrade --db URL` first" in capsys.readouterr().err
    assert not out.exists()
    assert main(["analyze", "--db", url, "--out", str(out)]) == 2
    assert not out.exists()
