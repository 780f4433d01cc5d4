"""The group-commit writer's SQL: multi-row inserts and CASE updates round-trip every type."""

from __future__ import annotations

from datetime import UTC, datetime

from sqlalchemy import select

from app.data.db import make_engine, session_factory, upgrade
from app.data.models import AutonomyChange, Trial, TrialInput, TrialStatus
from app.live.writer import WriteSet, write_sets


def _trial(i: int) -> dict:
    return {
        "token": f"token-{i:04d}-xxxxxxxx", "seed": 2**31 + i, "settings": {"a": [1, 2]},
        "autonomy": {"R1": 0.5}, "repair": {}, "controller_config": {}, "kind": "demo",
        "status": str(TrialStatus.PENDING), "tick": 0, "time": 0.0, "paused_seconds": 0.0,
        "created_at": datetime(2026, 1, 2, 3, 4, 5, 678000, tzinfo=UTC),
    }  # fmt: skip


def test_rows_round_trip_through_multi_row_statements(database):
    url = database
    upgrade(url)
    engine = make_engine(url)
    first = WriteSet()
    for i in range(700):  # more than one INSERT chunk
        first.insert(Trial, _trial(i))
    write_sets(engine, [first])
    second, third = WriteSet(), WriteSet()
    for i in range(1, 701):
        second.update(Trial, i, tick=i, time=i / 10)
    third.update(Trial, 5, tick=50, time=5.5)  # a later update of the same row wins
    third.update(Trial, 6, status="running", status_reason=None)
    when = datetime(2026, 5, 6, 7, 8, 9, tzinfo=UTC)
    third.insert(
        TrialInput,
        {"trial_id": 1, "seq": None, "source": "controller", "tick": 3, "time": 0.3,
         "position": 0, "kind": "set_repair", "payload": {"strategies": ["apology"]},
         "accepted": False, "reason": "x", "received_at": when},
    )  # fmt: skip
    third.insert(
        AutonomyChange,
        {"trial_id": 1, "tick": 3, "time": 0.3, "robot": "R1", "level": None,
         "repair": None, "source": "controller"},
    )  # fmt: skip
    write_sets(engine, [second, third])
    with session_factory(engine)() as s:
        trials = s.scalars(select(Trial).order_by(Trial.id)).all()
        assert len(trials) == 700
        assert [(t.tick, t.time) for t in trials[:6]] == [
            (1, 0.1), (2, 0.2), (3, 0.3), (4, 0.4), (50, 5.5), (6, 0.6)
        ]  # fmt: skip
        assert trials[5].status == "running" and trials[699].seed == 2**31 + 699
        assert trials[0].settings == {"a": [1, 2]}
        assert trials[0].created_at.replace(tzinfo=UTC) == _trial(0)["created_at"]
        inp = s.scalar(select(TrialInput))
        assert (
            inp.seq is None and inp.accepted is False and inp.payload["strategies"] == ["apology"]
        )
        assert inp.received_at.replace(tzinfo=UTC) == when
        change = s.scalar(select(AutonomyChange))
        assert change.level is None and change.repair is None
    engine.dispose()


def test_a_dead_writer_process_fails_its_batch_and_is_replaced(database):
    import asyncio

    from app.live.writer import Writer

    url = database
    upgrade(url)
    engine = make_engine(url)

    async def go():
        writer = Writer(engine, mode="process")
        writer.start()
        ws = WriteSet()
        ws.insert(Trial, _trial(1))
        await writer.commit(ws)
        writer._proc.kill()
        writer._proc.join(5)
        lost = WriteSet()
        lost.insert(Trial, _trial(2))
        failed = None
        try:
            await writer.commit(lost)
        except Exception as exc:
            failed = exc
        later = WriteSet()
        later.insert(Trial, _trial(3))
        await writer.commit(later)
        await writer.stop()
        return failed

    failed = asyncio.run(go())
    assert failed is not None and "gone" in str(failed)
    with session_factory(engine)() as s:
        assert [t.token for t in s.scalars(select(Trial).order_by(Trial.id))] == [
            _trial(1)["token"],
            _trial(3)["token"],
        ]
    engine.dispose()
