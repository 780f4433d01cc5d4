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
        "timeline": timeline,
        "trials": trials,
        "answers": answers,
        "actions": records.actions_of(s, target=row.code),
        "created_at": row.created_at,
    }


__all__ = ["participant_details"]
