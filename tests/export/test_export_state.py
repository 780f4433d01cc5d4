"""An export's state (app.data.export.state): running while a participant is active, a game of
the scope may still run (the trial statuses' own live set) or its study is open or paused."""

from collections import Counter

from app.data.console_models import STUDY_STATUSES, StudyStatus
from app.data.export.scope import ParticipantRef, Scope, TrialRef
from app.data.export.state import state_of
from app.data.models import LIVE_STATUSES, TrialStatus
from app.data.repositories.exports import IdStatus, NameStatus
from app.data.study_models import ParticipantStatus

ALICE = ParticipantRef(1, "alice", "s")


def scope(trial_ids: list[int]) -> Scope:
    trials = [TrialRef(i, ALICE, i, "main", None, None, None, i, i, None) for i in trial_ids]
    return Scope([ALICE], trials, {}, {"trials": Counter()}, selected="s")


def state(trial: TrialStatus, participant=ParticipantStatus.COMPLETED, study=StudyStatus.CLOSED):
    return state_of(
        scope([7]),
        [IdStatus(1, participant)],
        [IdStatus(7, trial), IdStatus(8, TrialStatus.RUNNING)],  # 8: a game of another scope
        [NameStatus("s", study)],
    )


def test_a_game_still_live_keeps_the_export_running_and_an_ended_one_does_not():
    for status in TrialStatus:
        st = state(status)
        assert (st.state, st.live_games) == (
            ("running", 1) if status in LIVE_STATUSES else ("finished", 0)
        ), status
    assert {str(s) for s in LIVE_STATUSES} == {"pending", "running", "paused"}


def test_an_active_participant_or_a_study_not_closed_keeps_it_running():
    ended = TrialStatus.ENDED
    assert state(ended, participant=ParticipantStatus.ACTIVE).active_participants == 1
    assert state(ended, participant=ParticipantStatus.ACTIVE).running
    for study in STUDY_STATUSES:
        assert state(ended, study=study).running == (study != StudyStatus.CLOSED)
