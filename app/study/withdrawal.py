"""A participant withdraws: flagged ``withdrawn``; with the protocol's ``withdrawal.data: delete``
also their answers, the logs of their games and their recruitment ids are erased.

The participant's row stays either way (its status is what the monitor counts and what keeps the
code from entering again); its counterbalancing slot is released like a dropout's.
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.data.base import utcnow
from app.data.repositories import study as study_repo
from app.data.repositories.study import TRIAL_LOGS, trial_ids_of


def withdraw(
    s: Session, participant_id: int, *, delete_data: bool, code: str | None = None
) -> list[int]:
    """Flag the participant withdrawn, with outcome ``withdrawn`` and its `code` (and erase
    their data if asked); their trial ids."""
    row = study_repo.participant(s, participant_id)
    if row is None:
        raise LookupError("no such participant")
    # first: a refused move changes nothing
    study_repo.mark_withdrawn(s, row.id, outcome_code=code, at=utcnow())
    trial_ids = trial_ids_of(s, row.id)
    if delete_data:
        study_repo.erase_answers_and_logs(s, row.id, trial_ids, row.session_id)
        study_repo.forget_identifiers(s, row.id)
    return trial_ids


__all__ = ["TRIAL_LOGS", "trial_ids_of", "withdraw"]
