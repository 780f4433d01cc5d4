"""Row builders of the per-participant files: participants, pages, surveys, fits, trust, and
the console's actions, interaction events and turned-away visits.

Each ``*_table`` function is pure: it turns the named records read by
:mod:`app.data.repositories.exports` into the file's rows; the ``*_rows(s, scope)`` functions
read those records from the export's snapshot and hand them over.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Iterator, Mapping
from typing import Any

from sqlalchemy.orm import Session

from app.constants import ROBOTS
from app.data.console_models import ConsoleAction
from app.data.export.participant_columns import PARTICIPANTS
from app.data.export.reasons import Exclusion, Reason, explain
from app.data.export.schema import FIT_PARAMETERS, STATISTICS
from app.data.export.scope import (
    TRUST_ITEMS,
    Row,
    Scope,
    StudyInfo,
    as_json,
    in_columns,
    joined,
    utc,
)
from app.data.repositories import exports
from app.data.study_models import StudyParticipant, VisitorOutcome
from app.trust.registry import DYNAMICS, PAPER


# -- participants ------------------------------------------------------------------------------
def exclusions_by_code(
    records: Iterable[exports.ExclusionRecord], codes: Collection[str]
) -> dict[str, Exclusion]:
    """The latest experimenter exclusion per participant code, from the console's log."""
    out: dict[str, Exclusion] = {}
    for r in records:
        if r.target in codes:
            out[str(r.target)] = Exclusion(str(r.experimenter), utc(r.at), str(r.reason or ""))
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
    rows = exports.participants(s, wanted)
    codes = {r.code for r in rows}
    excluded = exclusions_by_code(exports.exclusions(s), codes) if codes else {}
    return participant_table(scope, rows, exports.last_pages(s, wanted), excluded)


def participant_table(
    scope: Scope,
    participants: Iterable[StudyParticipant],
    last_pages: Mapping[int, exports.LastPage],
    exclusions: Mapping[str, Exclusion],
) -> Iterator[Row]:
    """One row per participant, in the order given (by code)."""
    for r in participants:
        why = _reason(r, scope.info(r.study), exclusions.get(r.code))
        params = r.params or {}
        reported = r.reported_trust or {}
        grounding = r.grounding or {}
        withdrawn = r.status == "withdrawn" or bool(getattr(r, "withdrawn", False))
        last = last_pages.get(r.id)
        row = {
            "participant": r.code,
            "study": r.study,
            "status": r.status,
            "status_reason": why.text,
            "excluded": bool(r.excluded),
            "withdrawn": withdrawn,
            "order_row": r.order_row,
            "condition_order": joined(r.condition_order),
            "prolific_pid": params.get("PROLIFIC_PID"),
            "crowd_study_id": params.get("STUDY_ID"),
            "crowd_session_id": params.get("SESSION_ID"),
            "started_at": utc(r.created_at),
            "ended_at": utc(r.completed_at),
            "last_seen_at": utc(r.updated_at),
            "position": r.position,
            "page": last.page if last is not None and last.position == r.position else None,
            "practice_trials": r.practice_done,
            "attention_failures": r.attention_failures,
            "reported_trust_R1": reported.get("R1"),
            "reported_trust_R2": reported.get("R2"),
            "grounding": grounding.get("source"),
            "seed": r.seed,
            "outcome": r.outcome,
            "outcome_code": r.outcome_code,
            "excluded_by": why.excluded_by,
            "exclusion_reason": why.exclusion_reason,
            "team_labels": joined(
                [f"{c}={n}" for c, n in ((r.assignment or {}).get("labels") or {}).items()]
            ),
        }
        yield in_columns(PARTICIPANTS.header, row)


def console_action_rows(s: Session, scope: Scope) -> Iterator[Row]:
    return console_action_table(scope, exports.console_actions(s))


def console_action_table(scope: Scope, actions: Iterable[ConsoleAction]) -> Iterator[Row]:
    """The console's log: every experimenter's action on the exported study (or on every
    study), with who, when, what on which target and why."""
    codes = {p.code for p in scope.participants}
    for a in actions:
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
    return visitor_table(exports.visitor_outcomes(s, scope.selected))


def visitor_table(visits: Iterable[VisitorOutcome]) -> Iterator[Row]:
    """The visits turned away before consent, of the exported study (or of every study)."""
    for v in visits:
        rule = v.reason.split(":", 1)[0] if v.outcome == "screened_out" else v.outcome
        yield (v.id, utc(v.at), v.study, v.outcome, rule, v.reason)


def interaction_rows(s: Session, scope: Scope) -> Iterator[Row]:
    return interaction_table(scope, exports.interactions(s, {p.id for p in scope.participants}))


def interaction_table(
    scope: Scope, events: Mapping[int, list[exports.InteractionRecord]]
) -> Iterator[Row]:
    for p in scope.participants:
        for n, r in enumerate(events.get(p.id, [])):
            yield (p.code, n + 1, r.position, r.page, r.kind, r.tick, r.value, r.width,
                   r.height, r.client_ms, utc(r.at))  # fmt: skip


def page_rows(s: Session, scope: Scope) -> Iterator[Row]:
    return page_table(scope, exports.page_visits(s, {p.id for p in scope.participants}))


def page_table(scope: Scope, visits: Mapping[int, list[exports.PageVisitRecord]]) -> Iterator[Row]:
    for p in scope.participants:
        mine = visits.get(p.id, [])
        for n, row in enumerate(mine):
            entered = utc(row.at)
            left = utc(mine[n + 1].at) if n + 1 < len(mine) else None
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
    return survey_table(scope, exports.answers(s, {p.id for p in scope.participants}))


def survey_table(scope: Scope, answers: Mapping[int, list[exports.AnswerRecord]]) -> Iterator[Row]:
    for p in scope.participants:
        info = scope.info(p.study)
        for n, r in enumerate(answers.get(p.id, []), start=1):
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
    return fit_table(scope, exports.groundings(s, {p.id for p in scope.participants}))


def fit_table(scope: Scope, groundings: Mapping[int, Any]) -> Iterator[Row]:
    """Per participant the six statistics of the paper's grounding, or every parameter of a
    trust-dynamics grounding: the value the filter used (its ``dynamics``) and the practice
    fit's estimate, standard error, identified and source as the fit reports them."""
    from app.trust.dynamics import DynamicsParams

    for p in scope.participants:
        g = groundings.get(p.id)
        if not g:
            continue
        fit = g.get("fit") or {}
        dynamics = g.get("model") == DYNAMICS and isinstance(g.get("dynamics"), dict)
        if dynamics:
            used: Mapping[str, Any] = DynamicsParams.from_dict(g["dynamics"]).flat()
            names: tuple[str, ...] = FIT_PARAMETERS
            estimate = fit.get("estimate") or {}
        else:
            used, names, estimate = g.get("theta") or {}, STATISTICS, fit.get("theta") or {}
        identified = fit.get("identified") or {}
        source = fit.get("source") or {}
        why = fit.get("not_identified") or {}
        for name in names:
            yield (
                p.code,
                name,
                g.get("source"),
                used.get(name),
                estimate.get(name),
                (fit.get("se") or {}).get(name),
                fit.get("converged"),
                fit.get("loglik"),
                g.get("n_commands"),
                g.get("reason"),
                DYNAMICS if dynamics else PAPER,
                identified.get(name) if dynamics else None,
                source.get(name) if dynamics else None,
                why.get(name) if dynamics else None,
            )


#: the pages whose trust answers are probes (after a game)
PROBE_KINDS = ("trust_probe", "practice")


def trust_rows(s: Session, scope: Scope) -> Iterator[Row]:
    wanted = {p.id for p in scope.participants}
    return trust_table(
        scope,
        exports.reported_trust(s, wanted),
        exports.probe_answers(s, wanted, kinds=PROBE_KINDS, items=tuple(TRUST_ITEMS)),
    )


def trust_table(
    scope: Scope,
    reported: Mapping[int, Mapping[str, Any]],
    probe_answers: Iterable[exports.ProbeAnswer],
) -> Iterator[Row]:
    """Reported trust per game per robot: what grounding fitted with, and the probes."""
    probes: dict[tuple[int, str, str | None, int], dict[str, float]] = {}
    for a in probe_answers:
        if a.numeric is not None and a.trial is not None:
            phase = "practice" if a.kind == "practice" else "main"
            key = (int(a.participant_id), phase, a.condition, int(a.trial))
            probes.setdefault(key, {})[TRUST_ITEMS[a.item]] = float(a.numeric)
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
    "PROBE_KINDS",
    "console_action_rows",
    "console_action_table",
    "exclusions_by_code",
    "fit_rows",
    "fit_table",
    "interaction_rows",
    "interaction_table",
    "page_rows",
    "page_table",
    "participant_rows",
    "participant_table",
    "survey_rows",
    "survey_table",
    "trust_rows",
    "trust_table",
    "visitor_rows",
    "visitor_table",
]
