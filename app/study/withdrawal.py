"""A participant withdraws: flagged ``withdrawn``; with the protocol's ``withdrawal.data: delete``
also their answers, the logs of their games and their recruitment ids are erased.

The participant's row stays either way (its status is what the monitor counts and what keeps the
code from entering again); its counterbalancing slot is released like a dropout's.
"""

from __future__ import annotations

from sqlalchemy import delete, select, update
from sqlalchemy.orm import Session

from app.data.base import utcnow
from app.data.models import (
    AutonomyChange,
    GameEventRow,
    OutcomeRow,
    ParticipantSession,
    RelationalEventRow,
    TrialInput,
    TrustWindow,
)
from app.data.study_models import ParticipantStatus, StudyParticipant, StudyTrial, SurveyAnswer

#: the per-trial log tables erased on deletion (the trial rows stay, emptied of content)
TRIAL_LOGS = (TrialInput, RelationalEventRow, GameEventRow, OutcomeRow, AutonomyChange, TrustWindow)


def trial_ids_of(s: Session, participant_id: int) -> list[int]:
    """The ids of the participant's trials (practice and main)."""
    return list(
        s.scalars(select(StudyTrial.trial_id).where(StudyTrial.participant_id == participant_id))
    )


def withdraw(
    s: Session, participant_id: int, *, delete_data: bool, code: str | None = None
) -> list[int]:
    """Flag the participant withdrawn, with outcome ``withdrawn`` and its `code` (and erase
    their data if asked); their trial ids."""
    row = s.get(StudyParticipant, participant_id)
    if row is None:
        raise LookupError("no such participant")
    row.move_to(ParticipantStatus.WITHDRAWN)  # first: a refused move changes nothing
    trial_ids = trial_ids_of(s, row.id)
    now = utcnow()
    row.updated_at = now
    row.completed_at = row.completed_at or now
    row.outcome = "withdrawn"
    row.outcome_code = code
    if delete_data:
        s.execute(delete(SurveyAnswer).where(SurveyAnswer.participant_id == row.id))
        for table in TRIAL_LOGS:
            if trial_ids:
                s.execute(delete(table).where(table.trial_id.in_(trial_ids)))
        row.params = {}
        row.prolific_pid = None
        row.reported_trust = None
        row.grounding = None
        if row.session_id is not None:
            s.execute(
                update(ParticipantSession)
                .where(ParticipantSession.id == row.session_id)
                .values(external_id=None, data={})
            )
    return trial_ids


__all__ = ["TRIAL_LOGS", "trial_ids_of", "withdraw"]
