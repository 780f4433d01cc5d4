"""A participant as a request sees them: their flow, state and assignment (a read-only snapshot)."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any

from app.data.study_models import StudyParticipant
from app.study.flow import Assignment, Flow, FlowError, FlowState, Page
from app.study.protocol import Protocol


class UnknownParticipant(FlowError):
    status = 404


@dataclass(frozen=True)
class ParticipantView:
    """What a request needs of a participant: their flow and state (read-only snapshot)."""

    id: int
    code: str
    session_id: int | None
    flow: Flow
    state: FlowState
    assignment: Assignment
    params: dict[str, str]
    completion_code: str
    reported_trust: dict[str, float] | None
    grounding: dict[str, Any] | None
    status: str
    outcome: str | None = None  # how the participation ended (None while it goes on)
    outcome_code: str | None = None
    seen_at: datetime | None = None  # the last change of the participant's record
    started_at: datetime | None = None  # when they consented (the session limit's start)

    @property
    def page(self) -> Page:
        return self.flow.page(self.state)

    @property
    def url(self) -> str:
        return self.flow.url(self.code, self.state)


def participant_view(protocol: Protocol, row: StudyParticipant) -> ParticipantView:
    """The snapshot of a stored participant (call it while ``row``'s session is open)."""
    state = FlowState(
        position=row.position,
        practice_started=row.practice_started,
        practice_done=row.practice_done,
        practice_probed=row.practice_probed,
        attention_failures=row.attention_failures,
        excluded=row.excluded,
    )
    assignment = Assignment.from_dict(row.assignment)
    return ParticipantView(
        id=row.id,
        code=row.code,
        session_id=row.session_id,
        flow=Flow(protocol, row.condition_order, assignment.labels),
        state=state,
        assignment=assignment,
        params=dict(row.params or {}),
        completion_code=row.completion_code,
        reported_trust=row.reported_trust,
        grounding=row.grounding,
        status=row.status,
        outcome=row.outcome,
        outcome_code=row.outcome_code,
        seen_at=row.updated_at,
        started_at=row.created_at,
    )


__all__ = ["ParticipantView", "UnknownParticipant", "participant_view"]
