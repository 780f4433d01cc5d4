"""The same schema, writer and recovery on PostgreSQL: the throwaway cluster of ``tests/pg.py``,
or the database ``SARTRUST_TEST_PG_URL`` names (emptied first)."""

from __future__ import annotations

import asyncio
import os

import pytest
from sqlalchemy import select, text

from app.data.db import make_engine, session_factory, upgrade
from app.data.models import RelationalEventRow, Trial, TrialInput
from app.live.manager import LiveManager
from app.live.rooms.clock import ManualClock
from app.live.settings import LiveSettings

pytestmark = pytest.mark.postgresql


@pytest.fixture
def pg_url(request) -> str:
    url = os.environ.get("SARTRUST_TEST_PG_URL")
    return url or request.getfixturevalue("pg_cluster").new_database()


class _Null:
    closed = False

    def send(self, text, tick_start=None):
        pass

    def close(self, code=1000):
        pass


def test_trials_run_commit_and_resume_on_postgres(pg_url):
    engine = make_engine(pg_url)
    with engine.begin() as conn:
        conn.execute(text("DROP SCHEMA public CASCADE"))
        conn.execute(text("CREATE SCHEMA public"))
    upgrade(pg_url)

    async def play() -> tuple[str, int]:
        clock = ManualClock()  # game time moves when the test says, not with the machine's load
        manager = LiveManager(engine=engine, live=LiveSettings(time_scale=20), clock=clock)
        await manager.start()
        rooms = [await manager.trials.create_trial(seed=i) for i in range(3)]
        conn = _Null()
        for room in rooms:
            room.attach(conn)
        for seq, inp in enumerate(
            ['{"kind":"inquire","robot":"R1"}', '{"kind":"treat"}', '{"kind":"move","target":2}'],
            start=1,
        ):
            rooms[0].handle_text(conn, f'{{"v":1,"type":"input","seq":{seq},"input":{inp}}}')
            await clock.advance(0.1)
        await clock.advance(1.0)
        await manager.stop()  # leaves the trials "running", as a crash would
        return rooms[0].token, rooms[0].committed_tick

    token, tick = asyncio.run(play())
    with session_factory(engine)() as s:
        trial = s.scalar(select(Trial).where(Trial.token == token))
        inputs = s.scalars(select(TrialInput).where(TrialInput.trial_id == trial.id)).all()
        events = s.scalars(
            select(RelationalEventRow).where(RelationalEventRow.trial_id == trial.id)
        ).all()
    assert [(i.seq, i.accepted) for i in inputs] == [(1, True), (2, False), (3, True)]
    assert [e.type for e in events][:2] == ["inquire", "report"]
    assert trial.tick >= tick - 10

    async def recover() -> tuple[str, int]:
        manager = LiveManager(engine=engine, live=LiveSettings(time_scale=20))
        await manager.start()
        room = manager.room(token)
        status, at = str(room.status), room.committed_tick
        await manager.stop()
        return status, at

    status, at = asyncio.run(recover())
    assert status == "paused" and at == trial.tick
    engine.dispose()
