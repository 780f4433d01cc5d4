"""A participant as the experimenter sees them: a pure row builder over the database.

Their timeline (every page with the time entered and spent), every trial with its outcome,
their survey answers, the grounding fit and the actions taken on them.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from app.console import studies as records
from app.console.registry import StudyRegistry
from app.data.base import utcnow
from app.data.models import LIVE_STATUSES
from app.data.repositories import study as study_repo
from app.data.repositories import trials as trials_repo
from app.study.flow import Flow


def participant_details(s: Session, registry: StudyRegistry, code: str) -> dict[str, Any] | None:
    """Everything the console's page of participant ``code`` shows; None if there is none."""
    row = study_repo.participant_anywhere(s, code)
    if row is None:
        return None
    service = registry.by_name.get(row.study)
    pages = Flow(service.protocol, row.condition_order).pages if service is not None else []
    moves = study_repo.transitions(s, row.id)
    now = utcnow()
    timeline = []
    for i, m in enumerate(moves):
        end = moves[i + 1].at if i + 1 < len(moves) else None
        spent = ((end or now) - m.at) if end is not None else None
        timeline.append(
            {
                "page": m.page,
                "position": m.to_position,
                "reason": m.reason,
                "at": m.at,
                "spent_s": round(spent.total_seconds(), 1) if spent is not None else None,
                "current": end is None,
            }
        )
    trials = []
    for st in study_repo.study_trials(s, row.id):
        t = trials_repo.latest_trial_by_id(s, st.trial_id)
        if t is None:
            continue
        outcome = trials_repo.outcome_of(s, t.id)
        trials.append(
            {
                "token": t.token,
                "phase": st.phase,
                "condition": st.condition,
                "index": st.index,
                "strategy": st.strategy,
                "status": t.status,
                "status_reason": t.status_reason,
                "success": outcome.success if outcome else None,
                "reason": outcome.reason if outcome else None,
                "duration": round(outcome.time, 1) if outcome else None,
                "commands": outcome.n_commands if outcome else None,
                "live": t.status in {str(x) for x in LIVE_STATUSES},
            }
        )
    answers = [
        {
            "page": a.page,
            "kind": a.kind,
            "condition": a.condition,
            "trial": a.trial,
            "item": a.item,
            "value": a.value,
            "at": a.at,
        }
        for a in study_repo.answers(s, row.id)
    ]
    page = pages[row.position].slug if 0 <= row.position < len(pages) else "?"
    return {
        "code": row.code,
        "study": row.study,
        "study_id": service.record.id if service is not None and service.record else None,
        "status": row.status,
        "excluded": row.excluded,
        "prolific_pid": row.prolific_pid,
        "params": row.params,
        "condition_order": row.condition_order,
        "order_row": row.order_row,
        "page": page,
        "reported_trust": row.reported_trust,
        "grounding": row.grounding,
        "dynamics_rows": dynamics_rows(row.grounding),
        "timeline": timeline,
        "trials": trials,
        "answers": answers,
        "actions": records.actions_of(s, target=row.code),
        "created_at": row.created_at,
    }


def _used(params: dict[str, Any], name: str) -> Any:
    """The value the participant's filter uses for parameter `name` of a trust-dynamics fit."""
    if name in (params.get("theta") or {}):
        return params["theta"][name]
    if name.startswith("gain_"):
        return (params.get("gains") or {}).get(name[5:])
    return params.get(name)


def dynamics_rows(grounding: dict[str, Any] | None) -> list[dict[str, Any]] | None:
    """A trust-dynamics grounding's parameters as the page lists them: the value the filter
    uses, the fit's SE, and whether it was fitted to this participant or is the population
    value (not identified by the practice, or not fitted per participant), with the reason.
    None for the paper's model."""
    if not grounding or grounding.get("model") != "trust-dynamics":
        return None
    params = grounding.get("dynamics") or {}
    fit = grounding.get("fit") or {}
    names = list(fit.get("estimate") or {}) or [
        *(params.get("theta") or {}),
        *(f"gain_{k}" for k in params.get("gains") or {}),
    ]
    identified = fit.get("identified") or {}
    reasons = fit.get("not_identified") or {}
    se = fit.get("se") or {}
    rows = []
    for name in names:
        reason = str(reasons.get(name, ""))
        if not identified and not reason:  # no fit ran: the grounding says why
            reason = str(grounding.get("reason", ""))
        if identified.get(name) and grounding.get("source") == "fit":
            status = "fit"
        elif reason.startswith("held"):
            status = "held"  # not a per-participant parameter
        else:
            status = "not identified"
        rows.append(
            {
                "name": name,
                "value": _used(params, name),
                "se": se.get(name) if status == "fit" else None,
                "status": status,
                "reason": reason if status != "fit" else "",
            }
        )
    order = {"fit": 0, "not identified": 1, "held": 2}
    return sorted(rows, key=lambda r: order[r["status"]])


__all__ = ["dynamics_rows", "participant_details"]
