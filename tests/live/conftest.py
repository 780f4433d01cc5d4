"""Fixtures for the live server: an app on a temporary SQLite file, run through TestClient."""

from __future__ import annotations

import asyncio
import functools
import json
from collections import defaultdict
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from sqlalchemy import create_engine, text
from starlette.testclient import TestClient

from app.data.models import TrialStatus
from app.game.engine import replay
from app.game.inputs import parse_input
from app.game.settings import GameSettings
from app.live.rooms.clock import Clock
from tests.conftest import app_settings


@pytest.fixture
def db_url(migrated_database) -> str:
    """SQLite, then PostgreSQL, migrated (``tests/conftest.py``)."""
    return migrated_database


@pytest.fixture
def make_client(db_url, start_app) -> Callable[..., TestClient]:
    """``make_client(clock=None, **live_settings)``: a started TestClient (lifespan run) on
    ``db_url`` (``app_settings`` of ``tests/conftest.py``, with metrics); ``clock`` replaces the
    wall clock (e.g. a ``ManualClock``)."""

    def make(clock: Clock | None = None, **live: Any) -> TestClient:
        return start_app(app_settings(db_url, live, metrics_enabled=True), clock=clock)

    return make


@pytest.fixture
def client(make_client) -> TestClient:
    return make_client()


@pytest.fixture
def query(db_url) -> Iterator[Callable[..., list[tuple]]]:
    """Run SQL against the database through a separate engine (what is committed)."""
    engine = create_engine(db_url)

    def run(sql: str, **params: Any) -> list[tuple]:
        with engine.connect() as conn:
            return [tuple(as_stored(v) for v in r) for r in conn.execute(text(sql), params)]

    yield run
    engine.dispose()


def as_stored(value: Any) -> Any:
    """A JSON column's value as SQLite returns it (text): PostgreSQL's driver parses it."""
    return json.dumps(value) if isinstance(value, dict | list) else value


def rows(db_url: str, sql: str, **params: Any) -> list[tuple]:
    """``sql`` on ``db_url`` through an engine of its own (what is committed; JSON as text)."""
    engine = create_engine(db_url)
    try:
        with engine.connect() as conn:
            return [tuple(as_stored(v) for v in r) for r in conn.execute(text(sql), params)]
    finally:
        engine.dispose()


def replayed_view(db_url: str, trial_id: int, seed: int, until_tick: int) -> dict[str, Any]:
    """The participant's view of a demo trial replayed from its seed and its logged inputs."""
    by_tick = defaultdict(list)
    for tick, payload in rows(
        db_url,
        "select tick, payload from trial_inputs where trial_id = :i order by tick, position",
        i=trial_id,
    ):
        by_tick[tick].append(parse_input(json.loads(payload)))
    game, _ = replay(seed, GameSettings(), {"R1": 0.9, "R2": 0.1}, by_tick, until_tick=until_tick)
    return game.human_view()


def new_trial(client: TestClient, seed: int = 3) -> str:
    response = client.get(f"/play?seed={seed}", follow_redirects=False)
    assert response.status_code == 303, response.text
    return response.headers["location"].rsplit("/", 1)[1]


def call(client: TestClient, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """Run coroutine function ``fn`` on the app's event loop."""
    return client.portal.call(functools.partial(fn, *args, **kwargs))


def wait_status(client: TestClient, token: str, status: str, timeout: float = 10.0) -> None:
    """Wait, on the app's loop, for the room's status change to ``status`` (an event, not a
    poll) and for the writes submitted up to then to commit, so that the database shows it;
    ``timeout`` only bounds a broken test."""
    manager = client.app.state.live
    room = manager.room(token)
    assert room is not None, token

    async def wait() -> None:
        await asyncio.wait_for(manager.wait_status(room, TrialStatus(status)), timeout)
        await asyncio.wait_for(manager.writer.flush(), timeout)

    call(client, wait)


def recv_until(ws, predicate: Callable[[dict], bool], limit: int = 5000) -> list[dict]:
    """Messages received until (and including) the first one matching ``predicate``."""
    seen = []
    for _ in range(limit):
        msg = json.loads(ws.receive_text())
        seen.append(msg)
        if predicate(msg):
            return seen
    raise AssertionError(f"no matching message in {limit}: last {seen[-3:]}")


def send_input(ws, seq: int, inp: dict) -> None:
    ws.send_text(json.dumps({"v": 1, "type": "input", "seq": seq, "input": inp}))
