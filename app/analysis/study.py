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
from app.analysis.models import Game, gee_tests, orders
from app.analysis.multiplicity import adjust
from app.study.protocol.analysis import AnalysisPlan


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
    plan: AnalysisPlan = field(default_factory=AnalysisPlan)
    plan_source: str = "the default protocol's plan"
    design: dict[str, Any] = field(default_factory=dict)
    running_note: str = ""  # the data are a snapshot of a running study: why (else empty)

    @property
    def selection(self) -> Selection:
        return Selection(self.conditions, self.labels, self.analysed, self.left_out)

    @property
    def all_tests(self) -> list[stats.TestResult]:
        return [*self.tests, self.preference]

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
            "plan": {
                "source": self.plan_source,
                "primary": [p.model_dump() for p in self.plan.primary],
                "correction": self.plan.correction,
                "alpha": self.plan.alpha,
            },
            "design": self.design,
            "partial": self.running_note or None,
        }


def _order_conditions(trials: Sequence[dict[str, Any]]) -> tuple[tuple[str, ...], dict[str, str]]:
    seen: dict[str, str] = {}
    for t in trials:
        c = t.get("condition")
        if t.get("phase") == "main" and c and c not in seen:
            seen[c] = t.get("condition_label") or ""
    ordered = sorted(seen, key=lambda c: (seen[c] or "~", c))  # by neutral label: Team A first
    return tuple(ordered), {c: seen[c] for c in ordered if seen[c]}


def _design(
    conditions: Sequence[str], games: Sequence[Game], analysed: Sequence[str]
) -> dict[str, Any]:
    """What the design is and which tests it supports (a sentence per test)."""
    order_of = orders(games)
    counts: dict[str, int] = {}
    for o in order_of.values():
        key = " → ".join(o)
        counts[key] = counts.get(key, 0) + 1
    both = [p for p in analysed if len(set(order_of.get(p, ()))) >= 2]
    within = len(conditions) >= 2
    separable = len(counts) >= 2
    supported = {
        "paired t": "supported: every analysed participant is measured in each condition "
        "(within-subject); the differences are assumed roughly normal",
        "wilcoxon": "supported: the paired non-parametric test for the 0–10 questionnaire items",
        "GEE": "supported: one observation per game, participants as clusters (robust SEs); "
        "period and order "
        + (
            "are estimable (more than one order)"
            if separable
            else "are not separable from condition (one order only)"
        ),
        "two-sample t": "not supported by a within-subject design (it treats the conditions' "
        "values as independent samples): reported as the paper's replication only",
        "binomial": "supported with two conditions: the preference against 1/2, "
        "Clopper–Pearson interval"
        if len(conditions) == 2
        else "not applicable (chi-square against equal shares with more than two conditions)",
    }
    return {
        "kind": "within-subject" if within else "one condition",
        "conditions": list(conditions),
        "orders": counts,
        "participants_with_every_condition": len(both),
        "supported": supported,
    }


@dataclass(frozen=True)
class Selection:
    """Who is analysed, in which conditions (in the order of the study's design): what the
    figures of trajectories, trust, success and autonomy need, decided before any test."""

    conditions: tuple[str, ...]
    labels: dict[str, str]
    analysed: tuple[str, ...]
    left_out: list[Left]


def select(data: StudyTables) -> Selection:
    """The completers not excluded nor withdrawn, and why everyone else is left out."""
    conditions, labels = _order_conditions(data["trials"])
    left_out: list[Left] = []
    analysed: list[str] = []
    for row in data["participants"]:
        if row["status"] == "completed" and not row.get("excluded") and not row.get("withdrawn"):
            analysed.append(row["participant"])
        else:
            why = row.get("status_reason") or row["status"]
            left_out.append(Left(row["participant"], row["status"], why))
    return Selection(conditions, labels, tuple(analysed), left_out)


def analyse(
    data: StudyTables, plan: AnalysisPlan | None = None, selection: Selection | None = None
) -> StudyResults:
    trials = data["trials"]
    surveys = data["surveys"]
    selection = selection or select(data)
    conditions, labels = selection.conditions, selection.labels
    analysed, left_out = list(selection.analysed), list(selection.left_out)
    chosen = set(analysed)
    m = stats.Measures(conditions=conditions, participants=tuple(analysed))
    for name in stats.OBJECTIVE:
        m.values[name] = {c: {p: None for p in analysed} for c in conditions}
    games: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for trial in trials:
        if (
            trial["participant"] in chosen
            and trial["phase"] == "main"
            and trial["status"] == "ended"
            and trial.get("success") is not None
        ):
            games.setdefault((trial["participant"], trial["condition"]), []).append(trial)
    no_success: dict[str, list[str]] = {}
    for (p, c), mine in games.items():
        if c not in conditions:
            continue
        wins = [g for g in mine if g["success"]]
        m.values["success_rate"][c][p] = len(wins) / len(mine)
        m.values["commands"][c][p] = sum(g["commands"] or 0 for g in mine) / len(mine)
        minutes = sum(g["duration"] for g in mine if (g["duration"] or 0) > 0) / 60.0
        if minutes > 0:
            sent = sum(g["commands"] or 0 for g in mine if (g["duration"] or 0) > 0)
            m.values["commands_per_minute"][c][p] = sent / minutes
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
    if data.running_note:
        notes.append(f"Partial analysis: {data.running_note}.")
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
    per_game = [
        Game(
            participant=g["participant"],
            condition=g["condition"],
            block=g.get("block"),
            index=int(g.get("index") or 0),
            success=bool(g["success"]),
            duration=g.get("duration"),
            commands=int(g.get("commands") or 0),
        )
        for mine in games.values()
        for g in mine
        if g["condition"] in conditions
    ]
    per_game.sort(key=lambda g: (g.participant, g.block or 0, g.condition, g.index))
    tests = stats.compare(m)
    for measure in stats.OBJECTIVE if len(conditions) >= 2 else ():
        found, left = gee_tests(measure, per_game, conditions)
        tests.extend(found)
        notes.extend(left)
    plan = plan or data.plan or AnalysisPlan()
    adjusted = adjust(
        [*tests, pref],
        [(p.measure, p.test) for p in plan.primary],
        method=plan.correction,
        alpha=plan.alpha,
    )
    tests, pref = adjusted[:-1], adjusted[-1]
    for t in tests:
        if t.note and not (t.test == "GEE" and t.p is not None):
            what = f"{t.test} {t.term}".strip()
            notes.append(f"{t.measure}, {what}, {t.condition_a} vs {t.condition_b}: {t.note}.")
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
        plan=plan,
        plan_source=data.plan_source,
        design=_design(conditions, per_game, analysed),
        running_note=data.running_note,
    )


__all__ = ["Left", "Selection", "StudyResults", "analyse", "select"]
