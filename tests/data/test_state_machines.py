"""Every status with transitions goes through one helper (app.data.state_machine): each machine
lists every status of its kind, and each illegal move is refused with a clear error that
changes nothing (the trial's room: tests/live/test_illegal_transitions.py; the study's console
page: tests/console/test_studies.py)."""

from __future__ import annotations

import itertools

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.console.data_jobs import JOB_MACHINE, Job
from app.data.console_models import STUDY_MACHINE, STUDY_STATUSES
from app.data.db import make_engine
from app.data.models import TRIAL_MACHINE, TrialStatus
from app.data.state_machine import IllegalTransition, StateMachine
from app.data.study_models import (
    PARTICIPANT_MACHINE,
    ParticipantStatus,
    StudyParticipant,
    SurveyAnswer,
)
from app.study.withdrawal import withdraw

MACHINES = {
    "trial": (TRIAL_MACHINE, {s.value for s in TrialStatus}),
    "participant": (PARTICIPANT_MACHINE, {s.value for s in ParticipantStatus}),
    "study": (STUDY_MACHINE, set(STUDY_STATUSES)),
    "data job": (JOB_MACHINE, {"queued", "running", "done", "failed"}),
}


def _illegal(machine: StateMachine) -> list[tuple[str, str]]:
    return [
        (old, new)
        for old, new in itertools.product(machine.statuses, repeat=2)
        if not machine.allows(old, new)
    ]


@pytest.mark.parametrize("name", MACHINES)
def test_each_machine_lists_every_status_of_its_kind(name):
    machine, statuses = MACHINES[name]
    assert set(machine.statuses) == statuses and machine.name == name


@pytest.mark.parametrize("name", MACHINES)
def test_each_illegal_move_of_each_machine_is_refused_clearly(name):
    machine, _ = MACHINES[name]
    assert _illegal(machine)  # every machine refuses something
    for old, new in _illegal(machine):
        with pytest.raises(IllegalTransition, match=f"^{name} x: {old} -> {new} is not allowed"):
            machine.check(old, new, f"{name} x")
    for old, targets in machine.moves.items():
        for new in targets:
            machine.check(old, new)  # legal: nothing raised


def test_the_error_says_where_a_status_may_go_or_that_it_is_final():
    with pytest.raises(IllegalTransition) as exc:
        TRIAL_MACHINE.check("pending", "paused", "trial 7")
    assert str(exc.value) == (
        "trial 7: pending -> paused is not allowed "
        "(from pending it may move to running, invalid, interrupted)"
    )
    with pytest.raises(IllegalTransition, match=r"\(ended is final\)$"):
        TRIAL_MACHINE.check("ended", "running")
    with pytest.raises(IllegalTransition, match="'lost' is not a study status; the statuses"):
        STUDY_MACHINE.check("lost", "open")
    assert STUDY_MACHINE.final == {"closed"} and PARTICIPANT_MACHINE.final == {"withdrawn"}


def test_a_table_that_moves_to_an_unlisted_status_is_refused():
    with pytest.raises(ValueError, match=r"moves to statuses it does not list: \['gone'\]"):
        StateMachine("thing", {"here": frozenset({"gone"})})


def test_a_job_refuses_an_illegal_move_and_keeps_its_state():
    job = Job(id="j1", kind="export", study="s", owner=1)
    job.move_to("running")
    job.move_to("done")
    with pytest.raises(IllegalTransition, match="data job j1: done -> running is not allowed"):
        job.move_to("running")
    assert job.state == "done"


@pytest.fixture
def session(migrated_sqlite_url):
    engine = make_engine(migrated_sqlite_url)
    with Session(engine) as s:
        yield s
    engine.dispose()


def _participant(s: Session, status: ParticipantStatus) -> StudyParticipant:
    row = StudyParticipant(
        code=f"c-{status}", study="s", seed=1, order_row=0, condition_order=[],
        assignment={}, completion_code="done", status=status,
    )  # fmt: skip
    s.add(row)
    s.flush()
    s.add(
        SurveyAnswer(
            participant_id=row.id, position=1, page="p", kind="survey", item="q", value="3"
        )
    )
    s.commit()
    return row


def test_a_withdrawn_participant_cannot_withdraw_again_and_nothing_is_erased(session):
    row = _participant(session, ParticipantStatus.WITHDRAWN)
    with pytest.raises(
        IllegalTransition,
        match=f"participant {row.code}: withdrawn -> withdrawn is not allowed \\(withdrawn is final\\)",
    ):
        withdraw(session, row.id, delete_data=True, code="W")
    session.rollback()
    stored = session.scalar(select(StudyParticipant).where(StudyParticipant.id == row.id))
    assert stored is not None and stored.status == "withdrawn" and stored.outcome_code is None
    answers = session.scalars(select(SurveyAnswer).where(SurveyAnswer.participant_id == row.id))
    assert len(list(answers)) == 1


@pytest.mark.parametrize(
    "status",
    [ParticipantStatus.ACTIVE, ParticipantStatus.COMPLETED, ParticipantStatus.EXCLUDED],
)
def test_a_participant_withdraws_from_any_status_but_withdrawn(session, status):
    row = _participant(session, status)
    withdraw(session, row.id, delete_data=False, code="W")
    assert row.status == "withdrawn" and row.outcome == "withdrawn"


def test_a_participant_refuses_an_illegal_move_and_keeps_its_status(session):
    row = _participant(session, ParticipantStatus.COMPLETED)
    with pytest.raises(IllegalTransition, match="completed -> active is not allowed"):
        row.move_to(ParticipantStatus.ACTIVE)
    with pytest.raises(IllegalTransition, match="completed -> dropped is not allowed"):
        row.move_to(ParticipantStatus.DROPPED)
    assert row.status == "completed"
