"""A trial's room refuses a status move its machine (app.data.models.TRIAL_MACHINE) does not
allow: a clear IllegalTransition, and nothing changes, in memory or in the database."""

from __future__ import annotations

import pytest

from app.data.models import TrialStatus
from app.data.state_machine import IllegalTransition
from tests.live.conftest import call, new_trial, recv_until, wait_status

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def db_url(migrated_sqlite_url) -> str:
    return migrated_sqlite_url


def _attempt(room, new: TrialStatus):
    async def run() -> IllegalTransition | None:
        try:
            room.transition(new, "a test")
        except IllegalTransition as exc:
            return exc
        return None

    return run


def test_an_illegal_move_of_a_trial_is_refused_and_changes_nothing(client, query):
    token = new_trial(client)
    manager = client.app.state.live
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, lambda m: m["type"] == "state")
        wait_status(client, token, "running")
        room = manager.room(token)
        (trial_id,) = query("select id from trials where token = :t", t=token)[0]
        before = query(
            "select from_status, to_status from trial_transitions where trial_id = :i order by id",
            i=trial_id,
        )
        refused = call(client, _attempt(room, TrialStatus.PENDING))
        assert str(refused) == (
            f"trial {trial_id}: running -> pending is not allowed "
            "(from running it may move to paused, ended, invalid, interrupted)"
        )
        assert room.status is TrialStatus.RUNNING and not room.failed
        # the trial goes on: an input is applied and acked
        ws.send_text('{"v":1,"type":"input","seq":1,"input":{"kind":"search"}}')
        recv_until(ws, lambda m: m["type"] == "ack" and m["seq"] == 1)
    wait_status(client, token, "paused")
    assert query("select status from trials where id = :i", i=trial_id) == [("paused",)]
    after = query(
        "select from_status, to_status from trial_transitions where trial_id = :i order by id",
        i=trial_id,
    )
    assert after[: len(before)] == before and ("running", "pending") not in after
    assert after[len(before) :] == [("running", "paused")]  # the disconnect, nothing else
