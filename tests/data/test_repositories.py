"""The repositories on a real SQLite database: the replaced-by walk, trial rows, study counts."""

from __future__ import annotations

import subprocess
import sys
from datetime import timedelta

import pytest

from app.data.base import utcnow
from app.data.db import make_engine, session_factory
from app.data.models import AutonomyChange, Trial, TrialTransition
from app.data.repositories import study as study_repo
from app.data.repositories import trials as trials_repo
from app.data.study_models import ParticipantStatus


def _fields(seed: int = 7) -> dict:
    return {
        "seed": seed, "settings": {}, "autonomy": {"R1": 0.9, "R2": 0.1},
        "repair": {"R1": ["apology"]}, "session_id": None, "kind": "demo", "label": None,
        "controller": None, "controller_config": {},
    }  # fmt: skip


@pytest.fixture
def sessions(migrated_database):
    engine = make_engine(migrated_database)
    yield session_factory(engine)
    engine.dispose()


def _chain(sessions, n: int) -> list[int]:
    """A trial replaced ``n`` times; the ids in order."""
    ids = []
    with sessions.begin() as s:
        trial = trials_repo.insert_trial(s, _fields(), token="token-0-xxxxxxxx")
        ids.append(trial.id)
        for i in range(n):
            trial = trials_repo.insert_trial(
                s, _fields(), token=f"token-{i + 1}-xxxxxxxx", replaces_id=trial.id
            )
            ids.append(trial.id)
    return ids


def test_latest_trial_follows_every_replacement(sessions):
    ids = _chain(sessions, 3)
    with sessions() as s:
        for trial_id in ids:
            assert trials_repo.latest_trial_by_id(s, trial_id).id == ids[-1]
        first = s.get(Trial, ids[0])
        assert first.replaced_by_id == ids[1]
        assert s.get(Trial, ids[1]).replaces_id == ids[0]


def test_latest_trial_refuses_a_chain_past_the_hop_limit(sessions):
    ids = _chain(sessions, 4)
    with sessions() as s:
        assert trials_repo.latest_trial_by_id(s, ids[0]).id == ids[-1]  # 4 hops: default ok
        with pytest.raises(trials_repo.ReplacementChainError, match="more than 3"):
            trials_repo.latest_trial(s, s.get(Trial, ids[0]), max_hops=3)
        assert trials_repo.latest_trial(s, s.get(Trial, ids[1]), max_hops=3).id == ids[-1]


def test_a_loop_of_replacements_is_an_error_not_a_hang(sessions):
    ids = _chain(sessions, 1)
    with sessions.begin() as s:
        s.get(Trial, ids[1]).replaced_by_id = ids[0]  # a broken database
    with sessions() as s, pytest.raises(trials_repo.ReplacementChainError):
        trials_repo.latest_trial_by_id(s, ids[0])


def test_insert_trial_writes_initial_autonomy_and_transition(sessions):
    with sessions.begin() as s:
        trial = trials_repo.insert_trial(s, _fields(), token="token-a-xxxxxxxx")
        trial_id = trial.id
    with sessions() as s:
        rows = s.query(AutonomyChange).filter_by(trial_id=trial_id).order_by("robot").all()
        assert [(r.robot, r.level, r.repair, r.source) for r in rows] == [
            ("R1", 0.9, ["apology"], "initial"),
            ("R2", 0.1, [], "initial"),
        ]
        (t,) = s.query(TrialTransition).filter_by(trial_id=trial_id).all()
        assert (t.from_status, t.to_status, t.reason) == (None, "pending", "created")
        summary = trials_repo.trial_summary(s, s.get(Trial, trial_id))
        assert summary["n_inputs"] == 0 and summary["replaced_by"] is None
        assert [x.id for x in trials_repo.live_trials(s)] == [trial_id]


def test_insert_trial_refuses_to_replace_a_missing_trial(sessions):
    with pytest.raises(LookupError), sessions.begin() as s:
        trials_repo.insert_trial(s, _fields(), token="token-b-xxxxxxxx", replaces_id=999)
    with sessions() as s:
        assert s.query(Trial).count() == 0  # nothing was written


def test_order_counts_count_completed_and_recently_active(sessions):
    now = utcnow()
    with sessions.begin() as s:
        for i, (row, status) in enumerate(
            [(0, "completed"), (0, "active"), (1, "active"), (1, "dropped"), (5, "completed")]
        ):
            p = study_repo.insert_participant(
                s, study="st", code=f"code-{i}-xxxxxx", seed=i, order_row=row, assignment={},
                condition_order=["a", "b"], params={"PROLIFIC_PID": f"pid{i}"},
                completion_code="C", first_page="consent",
            )  # fmt: skip
            p.status = status
        stale = study_repo.participant_by_pid(s, "st", "pid2")
        stale.updated_at = now - timedelta(hours=2)  # active but idle: a dropout
    with sessions() as s:
        completed, active = study_repo.order_counts(
            s, "st", 2, active_since=now - timedelta(hours=1)
        )
        assert (completed, active) == ([1, 0], [1, 0])
        assert study_repo.participant_by_code(s, "st", "code-3-xxxxxx").status == (
            ParticipantStatus.DROPPED
        )
        assert study_repo.participant_by_code(s, "other", "code-3-xxxxxx") is None


def test_the_table_modules_do_not_import_each_other():
    code = (
        "import sys; import app.data.study_models; "
        "assert 'app.data.models' not in sys.modules, 'study_models imports models'; "
        "import app.data.models"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
