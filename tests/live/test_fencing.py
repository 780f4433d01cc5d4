"""When a worker under shared hosting stops hosting its trials (fences itself), driven by the
test rather than by time: the test moves the worker's clock (the manager's, which its heartbeat
reads) and its heartbeat row in the database.

A worker drops every room and closes their sockets with 1012 when its heartbeat finds that its
expiry had passed before the renewal (the database's clock: others may have taken its trials),
when its own clock shows a whole lease without a heartbeat (a frozen process), or when its
heartbeat fails after ``lease_seconds - fence_margin``; then it gives its leases up. An
ordinary heartbeat changes nothing, however busy the machine: the lease is a minute.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest
from starlette.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.live.hosting.leases import HostingSettings, name_key
from tests.conftest import app_settings
from tests.console.conftest import sql
from tests.live.conftest import new_trial, rows

pytestmark = [pytest.mark.postgresql]

LEASE, MARGIN = 60.0, 5.0
HOSTING = HostingSettings(mode="shared", worker_name="a", lease_seconds=LEASE, renew_seconds=0.2,
                          fence_margin=MARGIN, sweep_seconds=3600)  # fmt: skip


class SteppedClock:
    """The wall clock, stepped forward when the test says (as a frozen process finds its clock
    when it runs again)."""

    def __init__(self) -> None:
        self.offset = 0.0

    def now(self) -> float:
        return time.monotonic() + self.offset

    def sleep(self, delay: float) -> Any:
        return asyncio.sleep(delay)


def until(predicate: Any, what: str, within: float = 60.0) -> None:
    """Poll ``predicate`` (``within`` bounds only a failing test)."""
    deadline = time.monotonic() + within
    while not predicate():
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


def a_heartbeat_goes_by(db_url: str) -> None:
    ((before,),) = rows(db_url, "select expires_at from live_workers where name = 'a'")
    until(lambda: rows(db_url, "select expires_at from live_workers where name = 'a'") != [
        (before,)], "no heartbeat")  # fmt: skip


@contextmanager
def hosting_a_trial(db_url: str, start_app: Any, clock: SteppedClock) -> Iterator[tuple]:
    """Worker ``a`` hosting a trial whose socket is open: (client, socket, trial id), once a
    heartbeat has gone by without fencing it."""
    client: TestClient = start_app(
        app_settings(db_url, live={"pause_limit": 3600}, hosting=HOSTING), clock=clock
    )
    token = new_trial(client)
    ((trial_id,),) = rows(db_url, "select id from trials where token = :t", t=token)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        assert json.loads(ws.receive_text())["type"] == "state"
        a_heartbeat_goes_by(db_url)
        a_heartbeat_goes_by(db_url)
        assert not client.app.state.live.leases.fenced
        assert rows(db_url, "select worker from trial_leases where trial_id = :i", i=trial_id) == [
            ("a",)
        ]
        yield client, ws, trial_id


def fenced(client: TestClient, ws: Any, db_url: str, trial_id: int) -> None:
    """The worker dropped the room (its socket closed with 1012), then gave its lease up."""
    until(lambda: client.app.state.live.leases.fenced or not client.app.state.live.rooms,
          "the worker went on hosting")  # fmt: skip
    with pytest.raises(WebSocketDisconnect) as closed:
        while True:
            ws.receive_text()
    assert closed.value.code == 1012
    until(lambda: not rows(db_url, "select 1 from trial_leases where trial_id = :i", i=trial_id),
          "the lease was kept")  # fmt: skip
    assert not client.app.state.live.rooms


def test_a_heartbeat_that_finds_its_expiry_passed_fences_the_worker(pg_cluster, start_app, caplog):
    db_url = pg_cluster.new_database()
    clock = SteppedClock()
    with hosting_a_trial(db_url, start_app, clock) as (client, ws, trial_id):
        # the heartbeat ran out (as if the worker had been frozen); its own clock saw nothing
        sql(db_url, "update live_workers set expires_at = clock_timestamp() where name = 'a'")
        fenced(client, ws, db_url, trial_id)
    assert "worker a: the heartbeat expired; dropping its 1 rooms" in caplog.text


def test_a_worker_whose_clock_shows_a_lease_without_heartbeat_fences_itself(
    pg_cluster, start_app, caplog
):
    db_url = pg_cluster.new_database()
    clock = SteppedClock()
    with hosting_a_trial(db_url, start_app, clock) as (client, ws, trial_id):
        clock.offset += LEASE + 1  # the database's clock did not move: only the worker knows
        fenced(client, ws, db_url, trial_id)
    assert "worker a: no heartbeat for a lease; dropping its 1 rooms" in caplog.text


def test_a_worker_whose_heartbeat_fails_past_the_fence_margin_fences_itself(
    pg_cluster, start_app, caplog
):
    db_url = pg_cluster.new_database()
    clock = SteppedClock()
    key = name_key("a") & (2**64 - 1)
    with hosting_a_trial(db_url, start_app, clock) as (client, ws, trial_id):

        def cut_off() -> None:
            """On the app's loop, so that no heartbeat starts in between: the heartbeat's
            connection (the one holding the name lock) is cut, and the worker's clock moves
            past ``lease_seconds - fence_margin``."""
            ((pid,),) = sql(
                db_url,
                "select pid from pg_locks where locktype = 'advisory' and objsubid = 1 "
                "and classid::bigint = :hi and objid::bigint = :lo",
                hi=key >> 32,
                lo=key & 0xFFFFFFFF,
            )
            sql(db_url, "select pg_terminate_backend(:p)", p=pid)
            clock.offset += LEASE - MARGIN + 1

        client.portal.call(cut_off)
        fenced(client, ws, db_url, trial_id)
        a_heartbeat_goes_by(db_url)  # on a new connection, the name lock taken again
    assert "worker a: heartbeat failed" in caplog.text
    assert "worker a: no heartbeat for too long; dropping its 1 rooms" in caplog.text
