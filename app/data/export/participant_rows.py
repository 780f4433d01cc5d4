"""Row builders of the per-participant files: participants, pages, surveys, fits, trust."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.constants import ROBOTS
from app.data.export.schema import STATISTICS
from app.data.export.scope import (
    TRUST_ITEMS,
    Row,
    Scope,
    StudyInfo,
    grouped_by_participant,
    joined,
    narrow,
    utc,
)
from app.data.study_models import StudyParticipant, StudyTransition, SurveyAnswer


# -- participants ------------------------------------------------------------------------------
def _status_reason(p: Any) -> str:
    if p.status == "completed":
        return "reached the debrief"
    if p.status == "excluded":
        return f"sent to the debrief by the attention rule ({p.attention_failures} failed)"
    if p.status == "withdrawn":
        return "withdrew"
    if p.status == "dropped":
        return "timed out: no move for the dropout horizon"
    if p.status == "active":
        return "has not reached the debrief"
    return str(p.status)


def participant_rows(s: Session, scope: Scope) -> Iterator[Row]:
    wanted = {p.id for p in scope.participants}
    q = narrow(select(StudyParticipant), StudyParticipant.id, wanted)
    rows = [r for r in s.scalars(q) if r.id in wanted]
    rows.sort(key=lambda r: r.code)
    last_page = {
        int(pid): (int(pos), str(page))
        for pid, pos, page in s.execute(
            narrow(
                select(
                    StudyTransition.participant_id,
                    StudyTransition.to_position,
                    StudyTransition.page,
                ),
                StudyTransition.participant_id,
                wanted,
            ).order_by(StudyTransition.id)
        )
    }
    for r in rows:
        params = r.params or {}
        reported = r.reported_trust or {}
        grounding = r.grounding or {}
        withdrawn = r.status == "withdrawn" or bool(getattr(r, "withdrawn", False))
        page = last_page.get(r.id, (r.position, None))
        yield (
            r.code,
            r.study,
            r.status,
            _status_reason(r),
            bool(r.excluded),
            withdrawn,
            r.order_row,
            joined(r.condition_order),
            params.get("PROLIFIC_PID"),
            params.get("STUDY_ID"),
            params.get("SESSION_ID"),
            utc(r.created_at),
            utc(r.completed_at),
            utc(r.updated_at),
            r.position,
            page[1] if page[0] == r.position else None,
            r.practice_done,
            r.attention_failures,
            reported.get("R1"),
            reported.get("R2"),
            grounding.get("source"),
            r.seed,
            r.outcome,
            r.outcome_code,
        )


def page_rows(s: Session, scope: Scope) -> Iterator[Row]:
    grouped = grouped_by_participant(
        s,
        scope,
        StudyTransition,
        StudyTransition.to_position,
        StudyTransition.page,
        StudyTransition.reason,
        StudyTransition.at,
        order=(StudyTransition.participant_id, StudyTransition.id),
    )
    for p in scope.participants:
        visits = grouped.get(p.id, [])
        for n, row in enumerate(visits):
            entered = utc(row.at)
            left = utc(visits[n + 1].at) if n + 1 < len(visits) else None
            seconds = (left - entered).total_seconds() if left and entered else None
            yield (
                p.code,
                n + 1,
                row.to_position,
                row.page,
                str(row.page).split("-")[0],
                row.reason,
                entered,
                left,
                seconds,
            )


# -- answers, fits, trust ----------------------------------------------------------------------
def _scale(info: StudyInfo, kind: str, item: str) -> tuple[float | None, float | None]:
    found = info.scales.get((kind, item))
    return found if found is not None else (None, None)


def survey_rows(s: Session, scope: Scope) -> Iterator[Row]:
    a = SurveyAnswer
    grouped = grouped_by_participant(
        s,
        scope,
        a,
        a.position,
        a.page,
        a.kind,
        a.condition,
        a.trial,
        a.item,
        a.value,
        a.numeric,
        a.at,
        order=(a.participant_id, a.position, a.trial, a.item, a.id),
    )
    for p in scope.participants:
        info = scope.info(p.study)
        for n, r in enumerate(grouped.get(p.id, []), start=1):
            robot = (
                TRUST_ITEMS.get(r.item)
                if r.kind in ("trust_survey", "trust_probe", "practice")
                else None
            )
            low, high = _scale(info, r.kind, r.item)
            yield (
                p.code,
                n,
                r.position,
                r.page,
                r.kind,
                r.condition,
                r.trial,
                r.item,
                robot,
                r.value,
                r.numeric,
                low,
                high,
                utc(r.at),
            )


def fit_rows(s: Session, scope: Scope) -> Iterator[Row]:
    wanted = {p.id: p for p in scope.participants}
    grounding = {
        int(pid): g
        for pid, g in s.execute(
            narrow(
                select(StudyParticipant.id, StudyParticipant.grounding),
                StudyParticipant.id,
                set(wanted),
            )
        )
        if pid in wanted
    }
    for p in scope.participants:
        g = grounding.get(p.id)
        if not g:
            continue
        fit = g.get("fit") or {}
        theta = g.get("theta") or {}
        for stat in STATISTICS:
            yield (
                p.code,
                stat,
                g.get("source"),
                theta.get(stat),
                (fit.get("theta") or {}).get(stat),
                (fit.get("se") or {}).get(stat),
                fit.get("converged"),
                fit.get("loglik"),
                g.get("n_commands"),
                g.get("reason"),
            )


def trust_rows(s: Session, scope: Scope) -> Iterator[Row]:
    """Reported trust per game per robot: what grounding fitted with, and the probes."""
    wanted = {p.id for p in scope.participants}
    reported = {
        int(pid): r or {}
        for pid, r in s.execute(
            narrow(
                select(StudyParticipant.id, StudyParticipant.reported_trust),
                StudyParticipant.id,
                wanted,
            )
        )
        if pid in wanted
    }
    probes: dict[tuple[int, str, str | None, int], dict[str, float]] = {}
    a = SurveyAnswer
    for pid, kind, cond, trial, item, numeric in s.execute(
        narrow(
            select(a.participant_id, a.kind, a.condition, a.trial, a.item, a.numeric),
            a.participant_id,
            wanted,
        ).where(a.kind.in_(("trust_probe", "practice")), a.item.in_(tuple(TRUST_ITEMS)))
    ):
        if pid in wanted and numeric is not None and trial is not None:
            key = (int(pid), "practice" if kind == "practice" else "main", cond, int(trial))
            probes.setdefault(key, {})[TRUST_ITEMS[item]] = float(numeric)
    for ref in scope.trials:
        low, high = scope.info(ref.participant.study).probe_scale
        probe = probes.get((ref.participant.id, ref.phase, ref.condition, ref.index))
        if probe is not None and len(probe) == len(ROBOTS):
            for robot in ROBOTS:
                g = (probe[robot] - low) / (high - low)
                yield (ref.id, robot, g, ref.participant.code, ref.phase, "probe")
        elif ref.phase == "practice" and reported.get(ref.participant.id):
            r = reported[ref.participant.id]
            for robot in ROBOTS:
                if robot in r:
                    yield (
                        ref.id,
                        robot,
                        float(r[robot]),
                        ref.participant.code,
                        ref.phase,
                        "survey",
                    )


__all__ = [
    "fit_rows",
    "page_rows",
    "participant_rows",
    "survey_rows",
    "trust_rows",
]
