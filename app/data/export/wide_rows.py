"""The analysis-ready table, ``participants_wide.csv``: one row per participant."""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from typing import Any

from sqlalchemy.orm import Session

from app.data.export.participant_columns import wide_table
from app.data.export.schema import Table
from app.data.export.scope import Row, Scope, TrialRef, joined
from app.data.repositories import exports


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


#: the pages whose answers the wide table shows
WIDE_KINDS = ("fluency", "nasa_tlx", "preference")


def wide_rows(s: Session, scope: Scope) -> Iterator[Row]:
    wanted = {p.id for p in scope.participants}
    ids = {t.id for t in scope.trials}
    return wide_table_rows(
        scope,
        exports.wide_answers(s, wanted, kinds=WIDE_KINDS),
        exports.participant_orders(s, wanted),
        exports.outcome_briefs(s, ids),
        exports.trial_statuses(s, ids),
    )


def wide_table_rows(
    scope: Scope,
    answers_read: Iterable[exports.WideAnswer],
    orders: Iterable[exports.ParticipantOrder],
    outcomes: Mapping[int, exports.OutcomeBrief],
    statuses: Mapping[int, str],
) -> Iterator[Row]:
    """One row per participant: their main games per condition (counted if ended) and their
    answers to the fluency, NASA-TLX and preference pages."""
    conditions, fluency, tlx = wide_conditions(scope)
    answers: dict[int, dict[tuple[str, str | None, str], float | str]] = {}
    for a in answers_read:
        answers.setdefault(int(a.participant_id), {})[(a.kind, a.condition, a.item)] = (
            a.numeric if a.numeric is not None else a.value
        )
    status = {o.id: (o.status, joined(o.condition_order)) for o in orders}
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
            wins = [g for g in games if g.success]
            row += [
                len(games),
                len(wins),
                len(wins) / len(games) if games else None,
                sum(g.time for g in wins) / len(wins) if wins else None,
                sum(g.n_commands for g in games) / len(games) if games else None,
            ]
            row += [mine.get(("fluency", c, item)) for item in fluency]
            row += [mine.get(("nasa_tlx", c, item)) for item in tlx]
        yield tuple(row)


def scope_wide_table(scope: Scope) -> Table:
    return wide_table(*wide_conditions(scope))


__all__ = [
    "WIDE_KINDS",
    "scope_wide_table",
    "wide_conditions",
    "wide_rows",
    "wide_table_rows",
]
