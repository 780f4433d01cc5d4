"""From the exported tables to SPEC §5's results: who is analysed, the measures, the tests.

Analysed: participants who completed the study and were neither excluded nor withdrew; the
others are listed by code with their status, never silently dropped. A game counts when it is
a main-phase game that ended with an outcome (replaced and invalid games do not), as in
``participants_wide.csv``. Per participant and condition: success rate, mean duration of the
successful games (none succeeded: no value, and the participant is listed), mean commands, each
fluency item and NASA-TLX item (Likert: Wilcoxon too).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from app.analysis import stats
from app.analysis.data import StudyTables


@dataclass(frozen=True)
class Left:
    participant: str
    status: str
    reason: str


@dataclass
class StudyResults:
    source: str
    conditions: tuple[str, ...]
    labels: dict[str, str]
    analysed: tuple[str, ...]
    left_out: list[Left]
    measures: stats.Measures
    descriptives: list[stats.Descriptive]
    tests: list[stats.TestResult]
    preference_counts: dict[str, int]
    preference: stats.TestResult
    notes: list[str] = field(default_factory=list)
    no_success: dict[str, list[str]] = field(default_factory=dict)  # condition -> codes

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "conditions": [{"id": c, "label": self.labels.get(c)} for c in self.conditions],
            "participants": {
                "analysed": list(self.analysed),
                "left_out": [vars(x) for x in self.left_out],
                "no_successful_game": self.no_success,
            },
            "descriptives": [{**vars(d), "missing": list(d.missing)} for d in self.descriptives],
            "tests": [t.to_dict() for t in self.tests],
            "preference": {"counts": self.preference_counts, "test": self.preference.to_dict()},
            "notes": list(self.notes),
        }


def _order_conditions(trials: Sequence[dict[str, Any]]) -> tuple[tuple[str, ...], dict[str, str]]:
    seen: dict[str, str] = {}
    for t in trials:
        c = t.get("condition")
        if t.get("phase") == "main" and c and c not in seen:
            seen[c] = t.get("condition_label") or ""
    ordered = sorted(seen, key=lambda c: (seen[c] or "~", c))  # by neutral label: Team A first
    return tuple(ordered), {c: seen[c] for c in ordered if seen[c]}


def analyse(data: StudyTables) -> StudyResults:
    participants = data["participants"]
    trials = data["trials"]
    surveys = data["surveys"]
    conditions, labels = _order_conditions(trials)
    left_out: list[Left] = []
    analysed: list[str] = []
    for p in participants:
        if p["status"] == "completed" and not p.get("excluded") and not p.get("withdrawn"):
            analysed.append(p["participant"])
        else:
            why = p.get("status_reason") or p["status"]
            if p.get("excluded") and p["status"] == "completed":
                why = "completed but flagged by an attention-check rule"
            left_out.append(Left(p["participant"], p["status"], why))
    chosen = set(analysed)
    m = stats.Measures(conditions=conditions, participants=tuple(analysed))
    for name in stats.OBJECTIVE:
        m.values[name] = {c: {p: None for p in analysed} for c in conditions}
    games: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for t in trials:
        if (
            t["participant"] in chosen
            and t["phase"] == "main"
            and t["status"] == "ended"
            and t.get("success") is not None
        ):
            games.setdefault((t["participant"], t["condition"]), []).append(t)
    no_success: dict[str, list[str]] = {}
    for (p, c), mine in games.items():
        if c not in conditions:
            continue
        wins = [g for g in mine if g["success"]]
        m.values["success_rate"][c][p] = len(wins) / len(mine)
        m.values["commands"][c][p] = sum(g["commands"] or 0 for g in mine) / len(mine)
        if wins:
            m.values["duration"][c][p] = sum(g["duration"] for g in wins) / len(wins)
    for c in conditions:
        lacking = [p for p in analysed if m.values["duration"][c][p] is None]
        if lacking:
            no_success[c] = lacking
    likert: list[str] = []
    for a in surveys:
        if (
            a["participant"] not in chosen
            or a.get("numeric") is None
            or a.get("condition") not in conditions
        ):
            continue
        if a["instrument"] == "fluency":
            name = a["item"]
        elif a["instrument"] == "nasa_tlx":
            name = f"tlx_{a['item']}"
        else:
            continue
        if name not in m.values:
            m.values[name] = {c: {p: None for p in analysed} for c in conditions}
            likert.append(name)
        m.values[name][a["condition"]][a["participant"]] = float(a["numeric"])
    m.likert = tuple(likert)
    preferences = {p: None for p in analysed}
    for a in surveys:
        if a["participant"] in chosen and a["instrument"] == "preference":
            preferences[a["participant"]] = a["value"]
    counts, pref = stats.preference_test(preferences, conditions)
    notes: list[str] = []
    if not analysed:
        notes.append("No participant completed the study: nothing to analyse.")
    if len(conditions) < 2:
        notes.append(
            f"Only {len(conditions)} condition(s) with main-phase games "
            f"({', '.join(conditions) or 'none'}): no comparison between conditions."
        )
    for c in conditions:
        without = [p for p in analysed if not games.get((p, c))]
        if without:
            notes.append(
                f"{len(without)} participant(s) have no finished game in {c}: "
                f"{', '.join(without)} (left out of that condition's tests)."
            )
    for c, codes in no_success.items():
        notes.append(
            f"No successful game in {c} for {', '.join(codes)}: no duration there "
            "(left out of the duration tests)."
        )
    tests = stats.compare(m)
    for t in tests:
        if t.note:
            notes.append(f"{t.measure}, {t.condition_a} vs {t.condition_b}: {t.note}.")
    if pref.note:
        notes.append(f"preference: {pref.note}.")
    return StudyResults(
        source=data.source,
        conditions=conditions,
        labels=labels,
        analysed=tuple(analysed),
        left_out=left_out,
        measures=m,
        descriptives=stats.describe(m),
        tests=tests,
        preference_counts=counts,
        preference=pref,
        notes=notes,
        no_success=no_success,
    )


__all__ = ["Left", "StudyResults", "analyse"]
