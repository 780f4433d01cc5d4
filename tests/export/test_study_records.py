"""A study record (the console's ``studies`` table) gives the export its protocol and slug."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from app.cli import main
from app.data.db import make_engine, session_factory, upgrade
from tests.export.synthetic import SYNTHETIC_PROTOCOL, add_participant, add_trial

PROTOCOL = SYNTHETIC_PROTOCOL


def test_a_study_records_protocol_labels_the_conditions_and_its_slug_selects_it(tmp_path: Path):
    from app.data.console_models import Study

    url = f"sqlite:///{tmp_path}/db.sqlite"
    upgrade(url)
    engine = make_engine(url)
    try:
        pid = add_participant(engine, 1)
        add_trial(engine, pid, 1, condition="baseline", n_events=5, seed=1)
        add_trial(engine, pid, 2, condition="trust_preserved", n_events=5, seed=2)
        with session_factory(engine).begin() as s:
            s.add(
                Study(
                    slug="syn", name="synthetic", protocol_text=PROTOCOL, protocol_source="syn.yaml"
                )
            )
    finally:
        engine.dispose()
    out = tmp_path / "out"
    assert main(["export", "--db", url, "--study", "syn", "--out", str(out), "--quiet"]) == 0
    trials = pd.read_csv(out / "trials.csv")
    assert dict(zip(trials.condition, trials.condition_label, strict=True)) == {
        "baseline": "Red team",
        "trust_preserved": "Blue team",
    }
