"""The group-commit writer's SQL: multi-row inserts and CASE updates round-trip every type."""

from __future__ import annotations

import time
from datetime import UTC, datetime

import pytest
from sqlalchemy import select

from app.data.db import make_engine, session_factory, upgrade
from app.data.models import AutonomyChange, Trial, TrialInput, TrialStatus
from app.live.storage.writer import WriteSet, write_sets


def _trial(i: int) -> dict:
    return {
        "token": f"token-{i:04d}-xxxxxxxx", "seed": 2**31 + i, "settings": {"a": [1, 2]},
        "autonomy": {"R1": 0.5}, "repair": {}, "controller_config": {}, "kind": "demo",
        "status": str(TrialStatus.PENDING), "tick": 0, "time": 0.0, "paused_seconds": 0.0,
        "created_at": datetime(2026, 1, 2, 3, 4, 5, 678000, tzinfo=UTC),
    }  # fmt: skip


def test_rows_round_trip_through_multi_row_statements(migrated_database):
    url = migrated_database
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


@pytest.mark.slow
def test_a_dead_writer_process_fails_what_was_in_flight_and_is_replaced(database):
    import asyncio

    from app.live.storage.writer import Writer

    url = database
    upgrade(url)
    engine = make_engine(url)

    async def go():
        # each commit sleeps 0.5 s after its sync: the kill lands while write set 2 is in flight
        writer = Writer(engine, mode="process", sync_delay=0.5)
        writer.start()
        ws = WriteSet()
        ws.insert(Trial, _trial(1))
        await writer.commit(ws)
        lost = WriteSet()
        lost.insert(Trial, _trial(2))
        pending = asyncio.ensure_future(writer.commit(lost))
        await asyncio.sleep(0.2)
        writer._proc.kill()
        failed = None
        try:
            await pending
        except Exception as exc:
            failed = exc
        later = WriteSet()
        later.insert(Trial, _trial(3))
        await writer.commit(later)
        await writer.stop()
        return failed

    failed = asyncio.run(go())
    # in flight when the process died: reported failed (whether it committed is unknown)
    assert failed is not None and "gone" in str(failed)
    with session_factory(engine)() as s:
        tokens = [t.token for t in s.scalars(select(Trial).order_by(Trial.id))]
    assert tokens[0] == _trial(1)["token"] and tokens[-1] == _trial(3)["token"]
    assert set(tokens) <= {_trial(i)["token"] for i in (1, 2, 3)}
    engine.dispose()


@pytest.mark.parametrize("mode", ["process", "thread"])
def test_what_arrives_while_a_commit_syncs_joins_the_next_commit(migrated_database, mode):
    """Group commit: 60 write sets submitted while a slow sync runs take a few transactions,
    and each set's callback runs in submission order, only once its row is in the database."""
    import asyncio

    from app.live.metrics import LiveMetrics
    from app.live.storage.writer import Writer

    url = migrated_database
    engine = make_engine(url)
    reader = make_engine(url)
    metrics = LiveMetrics()
    seen: list[tuple[int, int]] = []

    def visible() -> int:
        with reader.connect() as conn:
            return conn.exec_driver_sql("select count(*) from trials").scalar_one()

    async def go():
        writer = Writer(engine, metrics, mode=mode, sync_delay=0.05)
        writer.start()
        for i in range(60):
            ws = WriteSet()
            ws.insert(Trial, _trial(i))
            ws.on_commit.append(lambda i=i: seen.append((i, visible())))
            writer.submit(ws)
            if i % 20 == 0:
                await asyncio.sleep(0.01)  # the first of each 20 may go alone
        await writer.flush()
        await writer.stop()

    asyncio.run(go())
    assert [i for i, _ in seen] == list(range(60))
    assert all(n >= i + 1 for i, n in seen)  # acknowledged only once committed
    assert visible() == 60
    commits = metrics.write_seconds.count
    assert 1 <= commits <= 12
    assert sum(metrics.batches_per_commit.samples) == 60
    assert metrics.sync.summary()["p50_ms"] >= 50  # the emulated slow disk
    engine.dispose()
    reader.dispose()


@pytest.mark.parametrize("mode", ["process", "thread"])
def test_a_commit_interval_groups_commits_and_still_acknowledges_only_what_is_committed(
    migrated_database, mode
):
    """With ``commit_interval``, write sets submitted one every 10 ms share commits that begin
    at least that far apart; each callback still runs in submission order, only once its row
    is in the database."""
    import asyncio

    from app.live.metrics import LiveMetrics
    from app.live.storage.writer import Writer

    url = migrated_database
    engine = make_engine(url)
    reader = make_engine(url)
    metrics = LiveMetrics()
    seen: list[tuple[int, int]] = []
    interval = 0.1

    def visible() -> int:
        with reader.connect() as conn:
            return conn.exec_driver_sql("select count(*) from trials").scalar_one()

    async def go() -> float:
        writer = Writer(engine, metrics, mode=mode, commit_interval=interval)
        writer.start()
        first = WriteSet()
        first.insert(Trial, _trial(40))
        await writer.commit(first)  # the writer process is up (nothing waits for its start)
        commits0 = metrics.write_seconds.count
        t0 = time.monotonic()
        for i in range(40):
            ws = WriteSet()
            ws.insert(Trial, _trial(i))
            ws.on_commit.append(lambda i=i: seen.append((i, visible())))
            writer.submit(ws)
            await asyncio.sleep(0.01)
        await writer.flush()
        elapsed = time.monotonic() - t0
        await writer.stop()
        return elapsed, metrics.write_seconds.count - commits0

    elapsed, commits = asyncio.run(go())
    assert [i for i, _ in seen] == list(range(40))
    assert all(n >= i + 2 for i, n in seen)  # acknowledged only once committed
    assert visible() == 41
    # one submission every 10 ms: without the interval about one commit each; with it, a
    # commit begins at most every 0.1 s of the run (and one more, after the last)
    assert sum(metrics.batches_per_commit.samples) == 41
    assert commits <= elapsed / interval + 2
    assert max(metrics.batches_per_commit.samples) >= 3
    engine.dispose()
    reader.dispose()
