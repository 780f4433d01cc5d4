"""Exports that tell the whole story: the real reason of every participant's status, the
console's actions as their own table, the protocol stored with the study used by default, and
an export of a running study marked as such."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd
import pytest
from sqlalchemy import update

from app.cli import main
from app.data.console_models import ConsoleAction, Study
from app.data.db import make_engine, session_factory, upgrade
from app.data.export.reasons import AttentionRule, Exclusion, explain
from app.data.study_models import StudyParticipant
from tests.export.synthetic import SYNTHETIC_PROTOCOL, add_participant, add_trial

PROTOCOL = (
    SYNTHETIC_PROTOCOL
    + """\
attention_checks: {enabled: false}
analysis:
  correction: bonferroni
  primary:
    - {measure: commands, test: paired_t}
"""
)
AT = datetime(2026, 3, 1, 12, 30, tzinfo=UTC)


def build(tmp_path: Path, *, status: str = "closed", active: bool = False) -> str:
    """P000001 completed; P000002 excluded on the console with a reason; P000003 withdrew
    after the debrief; P000004 dropped out; P000005 active when `active`."""
    url = f"sqlite:///{tmp_path}/db.sqlite"
    upgrade(url)
    engine = make_engine(url)
    try:
        ids = [add_participant(engine, i) for i in range(1, 6 if active else 5)]
        for n, pid in enumerate(ids):
            add_trial(engine, pid, 2 * n + 1, condition="baseline", n_events=5, seed=n)
            add_trial(engine, pid, 2 * n + 2, condition="trust_preserved", n_events=5, seed=n + 9)
        with session_factory(engine).begin() as s:
            s.add(Study(slug="syn", name="synthetic", protocol_text=PROTOCOL,
                        protocol_source="syn.yaml", status=status))  # fmt: skip
            s.execute(update(StudyParticipant).where(StudyParticipant.id == ids[1])
                      .values(status="excluded", excluded=True))  # fmt: skip
            s.add(ConsoleAction(at=AT, experimenter="ann@lab.org", action="participant excluded",
                                target_kind="participant", target="P000002", study="synthetic",
                                reason="failed attention (simulated)", data={"from": "completed"}))  # fmt: skip
            s.add(ConsoleAction(at=AT, experimenter="ann@lab.org", action="study paused",
                                target_kind="study", target="syn", study="synthetic",
                                reason="lunch", data={"from": "open"}))  # fmt: skip
            s.add(ConsoleAction(at=AT, experimenter="bob@lab.org", action="study closed",
                                target_kind="study", target="other", study="other",
                                reason="not ours", data={}))  # fmt: skip
            s.execute(update(StudyParticipant).where(StudyParticipant.id == ids[2])
                      .values(status="withdrawn"))  # fmt: skip
            s.execute(update(StudyParticipant).where(StudyParticipant.id == ids[3])
                      .values(status="dropped", completed_at=None))  # fmt: skip
            if active:
                s.execute(update(StudyParticipant).where(StudyParticipant.id == ids[4])
                          .values(status="active", completed_at=None))  # fmt: skip
    finally:
        engine.dispose()
    return url


@pytest.mark.slow
def test_every_participant_has_the_real_reason_and_the_actions_are_a_table(tmp_path: Path):
    url = build(tmp_path)
    out = tmp_path / "out"
    assert main(["export", "--db", url, "--study", "synthetic", "--out", str(out), "--quiet"]) == 0
    people = pd.read_csv(out / "participants.csv", keep_default_na=False).set_index("participant")
    assert people.loc["P000001", "status_reason"] == "reached the debrief"
    excluded = people.loc["P000002"]
    assert excluded.status_reason == (
        "excluded by ann@lab.org on 2026-03-01 12:30 UTC: failed attention (simulated) "
        "(after reaching the debrief)"
    )
    assert "attention rule" not in excluded.status_reason
    assert (excluded.excluded_by, excluded.exclusion_reason) == (
        "experimenter", "failed attention (simulated)"
    )  # fmt: skip
    assert people.loc["P000003", "status_reason"] == "withdrew after reaching the debrief"
    assert people.loc["P000004", "status_reason"] == "timed out: no move for 60 minutes"
    assert people.loc["P000001", "excluded_by"] == ""
    actions = pd.read_csv(out / "console_actions.csv", keep_default_na=False)
    assert list(actions.action) == ["participant excluded", "study paused"]  # not the other study
    assert list(actions.participant) == ["P000002", ""]
    assert list(actions.reason) == ["failed attention (simulated)", "lunch"]
    assert json.loads(actions.data[0]) == {"from": "completed"}
    codebook = (out / "codebook.md").read_text()
    assert "`console_actions.csv`" in codebook and "`excluded_by`" in codebook
    package = json.loads((out / "datapackage.json").read_text())
    assert "console_actions" in {r["name"] for r in package["resources"]}
    assert package["sartrust"]["state"]["state"] == "finished"
    # the report lists each left-out participant with the same reason
    report = tmp_path / "report"
    assert main(["analyze", str(out), "--out", str(report)]) == 0
    results = json.loads((report / "results.json").read_text())
    left = {x["participant"]: x["reason"] for x in results["participants"]["left_out"]}
    assert left["P000002"] == excluded.status_reason
    assert left["P000003"] == "withdrew after reaching the debrief"


def test_the_stored_protocol_is_written_with_the_export_and_its_plan_is_used(tmp_path: Path):
    url = build(tmp_path)
    out, report = tmp_path / "out", tmp_path / "report"
    assert main(["export", "--db", url, "--out", str(out), "--quiet"]) == 0  # no --protocol
    assert (out / "protocol.yaml").read_text() == PROTOCOL
    wide = pd.read_csv(out / "participants_wide.csv")
    assert "baseline_easy" in wide.columns  # the protocol's fluency items, without --protocol
    assert main(["analyze", str(out), "--out", str(report)]) == 0
    results = json.loads((report / "results.json").read_text())
    assert results["plan"]["correction"] == "bonferroni"
    confirmatory = [t for t in results["tests"] if t["role"] == "confirmatory"]
    assert [(t["measure"], t["test"]) for t in confirmatory] == [("commands", "paired t")]


@pytest.mark.slow
def test_an_export_of_a_running_study_says_so_everywhere(tmp_path: Path, capsys):
    url = build(tmp_path, status="open", active=True)
    out, report = tmp_path / "out", tmp_path / "report"
    assert main(["export", "--db", url, "--study", "syn", "--out", str(out), "--quiet"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["state"] == "running"
    assert "1 of 5 participants have not finished" in summary["warning"]
    assert "synthetic is open" in summary["warning"]
    assert "warning: the study is still running" in captured.err
    state = json.loads((out / "datapackage.json").read_text())["sartrust"]["state"]
    assert (state["state"], state["active_participants"], state["study_status"]) == (
        "running", 1, {"synthetic": "open"}
    )  # fmt: skip
    assert "**Warning: the study is still running" in (out / "codebook.md").read_text()
    assert main(["analyze", str(out), "--out", str(report)]) == 0
    said = json.loads(capsys.readouterr().out)  # the command's summary says so too
    assert said["partial"].startswith("the study is still running")
    html = (report / "report.html").read_text()
    assert "Partial analysis:" in html and "1 of 5 participants have not finished" in html
    assert json.loads((report / "results.json").read_text())["partial"].startswith(
        "the study is still running"
    )
    # straight from the database: the same line
    assert main(["analyze", "--db", url, "--study", "syn", "--out", str(tmp_path / "r2")]) == 0
    assert "Partial analysis:" in (tmp_path / "r2" / "report.html").read_text()


RULE = AttentionRule(enabled=True, max_failures=0, on_exclusion="end")


@pytest.mark.parametrize(
    ("facts", "text", "by"),
    [
        ({"status": "excluded", "excluded": True, "attention_failures": 2, "rule": RULE},
         "sent to the debrief by the attention rule (2 failed)", "attention_rule"),
        ({"status": "completed", "excluded": True, "attention_failures": 1,
          "rule": AttentionRule(True, 0, "flag")},
         "reached the debrief; flagged by the attention rule (1 failed)", "attention_rule"),
        ({"status": "excluded", "excluded": True, "attention_failures": 0,
          "rule": AttentionRule(False, 0, "flag")},
         "excluded: flagged excluded, but the protocol has no attention checks and no "
         "experimenter's exclusion is on record", None),
        ({"status": "withdrawn", "completed": False}, "withdrew", None),
        ({"status": "withdrawn", "completed": True, "excluded": True,
          "exclusion": Exclusion("ann@lab.org", None, "asleep")},
         "withdrew after reaching the debrief; earlier excluded by ann@lab.org: asleep",
         "experimenter"),
        ({"status": "excluded", "excluded": True, "exclusion": Exclusion("ann@lab.org", None, "")},
         "excluded by ann@lab.org: (no reason given)", "experimenter"),
        ({"status": "active"}, "has not reached the debrief", None),
    ],
)  # fmt: skip
def test_the_reason_of_each_kind_of_ending(facts, text, by):
    base = {"status": "completed", "excluded": False, "attention_failures": 0,
            "completed": False, "rule": None, "exclusion": None}  # fmt: skip
    got = explain(**(base | facts))
    assert (got.text, got.excluded_by) == (text, by)
