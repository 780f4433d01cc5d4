"""Row builders of the per-participant files: participants, pages, surveys, fits, trust."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.constants import ROBOTS
from app.data.console_models import ConsoleAction
from app.data.export.reasons import Exclusion, Reason, explain
from app.data.export.schema import STATISTICS
from app.data.export.scope import (
    TRUST_ITEMS,
    Row,
    Scope,
    StudyInfo,
    as_json,
    grouped_by_participant,
    joined,
    narrow,
    utc,
)
from app.data.study_models import (
    InteractionEvent,
    StudyParticipant,
    StudyTransition,
    SurveyAnswer,
    VisitorOutcome,
)


# -- participants ------------------------------------------------------------------------------
def _exclusions(s: Session, codes: set[str]) -> dict[str, Exclusion]:
    """The latest experimenter exclusion per participant code, from the console's log."""
    out: dict[str, Exclusion] = {}
    if not codes:
        return out
    q = (
        select(ConsoleAction.target, ConsoleAction.experimenter, ConsoleAction.at,
               ConsoleAction.reason)
        .where(ConsoleAction.target_kind == "participant",
               ConsoleAction.action == "participant excluded")
        .order_by(ConsoleAction.id)
    )  # fmt: skip
    for target, who, at, reason in s.execute(q):
        if target in codes:
            out[str(target)] = Exclusion(str(who), utc(at), str(reason or ""))
    return out


def _reason(r: Any, info: StudyInfo, exclusion: Exclusion | None) -> Reason:
    return explain(
        status=str(r.status),
        excluded=bool(r.excluded),
        attention_failures=int(r.attention_failures or 0),
        completed=r.completed_at is not None and r.status != "active",
        rule=info.attention,
        exclusion=exclusion,
        dropout_minutes=info.dropout_minutes,
    )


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
    exclusions = _exclusions(s, {r.code for r in rows})
    for r in rows:
        why = _reason(r, scope.info(r.study), exclusions.get(r.code))
        params = r.params or {}
        reported = r.reported_trust or {}
        grounding = r.grounding or {}
        withdrawn = r.status == "withdrawn" or bool(getattr(r, "withdrawn", False))
        page = last_page.get(r.id, (r.position, None))
        yield (
            r.code,
            r.study,
            r.status,
            why.text,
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
            why.excluded_by,
            why.exclusion_reason,
            joined([f"{c}={n}" for c, n in ((r.assignment or {}).get("labels") or {}).items()]),
        )


def console_action_rows(s: Session, scope: Scope) -> Iterator[Row]:
    """The console's log: every experimenter's action on the exported study (or on every
    study), with who, when, what on which target and why."""
    codes = {p.code for p in scope.participants}
    q = select(ConsoleAction).order_by(ConsoleAction.id)
    for a in s.scalars(q):
        if (
            scope.selected is not None
            and a.study != scope.selected
            and not (a.target_kind == "participant" and a.target in codes)
        ):
            continue
        yield (
            a.id,
            utc(a.at),
            a.experimenter,
            a.action,
            a.target_kind,
            a.target,
            a.study,
            a.target if a.target_kind == "participant" and a.target in codes else None,
            a.reason,
            as_json(a.data or {}),
        )


def visitor_rows(s: Session, scope: Scope) -> Iterator[Row]:
    """The visits turned away before consent, of the exported study (or of every study)."""
    q = select(VisitorOutcome).order_by(VisitorOutcome.id)
    if scope.selected is not None:
        q = q.where(VisitorOutcome.study == scope.selected)
    for v in s.scalars(q):
        rule = v.reason.split(":", 1)[0] if v.outcome == "screened_out" else v.outcome
        yield (v.id, utc(v.at), v.study, v.outcome, rule, v.reason)


def interaction_rows(s: Session, scope: Scope) -> Iterator[Row]:
    e = InteractionEvent
    grouped = grouped_by_participant(
        s, scope, e, e.position, e.page, e.kind, e.tick, e.value, e.width, e.height,
        e.client_ms, e.at, order=(e.participant_id, e.id),
    )  # fmt: skip
    for p in scope.participants:
        for n, r in enumerate(grouped.get(p.id, [])):
            yield (p.code, n + 1, r.position, r.page, r.kind, r.tick, r.value, r.width,
                   r.height, r.client_ms, utc(r.at))  # fmt: skip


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
    "console_action_rows",
    "fit_rows",
    "page_rows",
    "participant_rows",
    "survey_rows",
    "trust_rows",
]
