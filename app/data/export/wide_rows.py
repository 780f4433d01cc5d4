"""The analysis-ready table, ``participants_wide.csv``: one row per participant."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.data.export.participant_columns import wide_table
from app.data.export.scope import Row, Scope, TrialRef, joined, narrow
from app.data.models import OutcomeRow, Trial
from app.data.study_models import StudyParticipant, SurveyAnswer


def wide_conditions(scope: Scope) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """(condition ids, fluency items, TLX items) of the wide table: the protocol's, else seen."""
    conditions: list[str] = []
    fluency: list[str] = []
    tlx: list[str] = []
    for p in scope.participants:
        info = scope.info(p.study)
        for bag, new in ((conditions, info.conditions), (fluency, info.fluency), (tlx, info.tlx)):
            bag += [x for x in new if x not in bag]
    if not conditions:
        conditions = sorted({t.condition for t in scope.trials if t.condition})
    return tuple(conditions), tuple(fluency), tuple(tlx)


def wide_rows(s: Session, scope: Scope) -> Iterator[Row]:
    conditions, fluency, tlx = wide_conditions(scope)
    a = SurveyAnswer
    answers: dict[int, dict[tuple[str, str | None, str], float | str]] = {}
    wanted = {p.id for p in scope.participants}
    for pid, kind, cond, item, value, numeric in s.execute(
        narrow(
            select(a.participant_id, a.kind, a.condition, a.item, a.value, a.numeric),
            a.participant_id,
            wanted,
        ).where(a.kind.in_(("fluency", "nasa_tlx", "preference")))
    ):
        if pid in wanted:
            answers.setdefault(int(pid), {})[(kind, cond, item)] = (
                numeric if numeric is not None else value
            )
    status = {
        int(i): (st, joined(order))
        for i, st, order in s.execute(
            narrow(
                select(
                    StudyParticipant.id, StudyParticipant.status, StudyParticipant.condition_order
                ),
                StudyParticipant.id,
                wanted,
            )
        )
        if i in wanted
    }
    ids = {t.id for t in scope.trials}
    outcomes = {
        int(t): (bool(ok), float(time), int(n))
        for t, ok, time, n in s.execute(
            narrow(
                select(
                    OutcomeRow.trial_id, OutcomeRow.success, OutcomeRow.time, OutcomeRow.n_commands
                ),
                OutcomeRow.trial_id,
                ids,
            )
        )
    }
    statuses = dict(s.execute(narrow(select(Trial.id, Trial.status), Trial.id, ids)).all())
    by_participant: dict[int, list[TrialRef]] = {}
    for t in scope.trials:
        by_participant.setdefault(t.participant.id, []).append(t)
    for p in scope.participants:
        st, order = status[p.id]
        mine = answers.get(p.id, {})
        pref = next((v for (k, _, _), v in mine.items() if k == "preference"), None)
        row: list[Any] = [p.code, st, order, pref]
        for c in conditions:
            games = [
                outcomes[t.id]
                for t in by_participant.get(p.id, [])
                if t.phase == "main"
                and t.condition == c
                and t.id in outcomes
                and statuses.get(t.id) == "ended"
            ]
            wins = [g for g in games if g[0]]
            row += [
                len(games),
                len(wins),
                len(wins) / len(games) if games else None,
                sum(g[1] for g in wins) / len(wins) if wins else None,
                sum(g[2] for g in games) / len(games) if games else None,
            ]
            row += [mine.get(("fluency", c, item)) for item in fluency]
            row += [mine.get(("nasa_tlx", c, item)) for item in tlx]
        yield tuple(row)


def scope_wide_table(scope: Scope):
    return wide_table(*wide_conditions(scope))


__all__ = [
    "scope_wide_table",
    "wide_conditions",
    "wide_rows",
]
