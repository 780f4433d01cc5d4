"""A synthetic study written straight into a migrated database (fast bulk inserts), for the
snapshot tests and ``bench/export.py``: participants, their practice and main trials, relational
events, outcomes. Not played games: only the shapes the export reads."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
from sqlalchemy import Engine, insert

from app.data.models import OutcomeRow, ParticipantSession, RelationalEventRow, Trial
from app.data.study_models import StudyParticipant, StudyTrial

T0 = datetime(2026, 1, 1, tzinfo=UTC)
TYPES = ("inquire", "instruct", "report", "comply", "refuse")

#: a two-condition protocol of the synthetic study, for tests that store it as a study's
SYNTHETIC_PROTOCOL = """\
name: synthetic
main:
  conditions:
    - {id: baseline, strategy: baseline, label: Red team}
    - {id: trust_preserved, strategy: trust_preserved, label: Blue team}
"""

def add_participant(engine: Engine, index: int, *, study: str = "synthetic") -> int:
    code = f"P{index:06d}"
    with engine.begin() as conn:
        session_id = conn.execute(
            insert(ParticipantSession).values(code=code, kind="study", data={}, created_at=T0)
        ).inserted_primary_key[0]
        return conn.execute(
            insert(StudyParticipant).values(
                code=code,
                study=study,
                session_id=session_id,
                seed=index,
                order_row=index % 2,
                condition_order=["baseline", "trust_preserved"][:: 1 if index % 2 == 0 else -1],
                assignment={},
                position=0,
                status="completed",
                params={},
                completion_code="C",
                reported_trust={"R1": 0.8, "R2": 0.3},
                created_at=T0,
                updated_at=T0,
                completed_at=T0 + timedelta(minutes=30),
            )
        ).inserted_primary_key[0]


def add_trial(
    engine: Engine,
    participant_id: int,
    index: int,
    *,
    condition: str | None = "baseline",
    n_events: int = 100,
    seed: int = 0,
) -> int:
    """One trial with `n_events` relational events (inserted in chunks) and an outcome."""
    rng = np.random.default_rng(seed)
    times = np.round(np.sort(rng.uniform(0, 300, n_events)), 1)
    with engine.begin() as conn:
        trial_id = conn.execute(
            insert(Trial).values(
                token=f"t{participant_id}-{index}-{seed}",
                kind="main" if condition else "practice",
                seed=seed,
                settings={},
                autonomy={"R1": 0.5, "R2": 0.5},
                status="ended",
                tick=3000,
                time=300.0,
                created_at=T0,
            )
        ).inserted_primary_key[0]
        conn.execute(
            insert(StudyTrial).values(
                participant_id=participant_id,
                trial_id=trial_id,
                phase="main" if condition else "practice",
                position=index,
                index=index,
                condition=condition,
                strategy=condition,
                block=0 if condition else None,
                seed=seed,
                created_at=T0,
            )
        )
        conn.execute(
            insert(OutcomeRow).values(
                trial_id=trial_id,
                tick=3000,
                time=300.0,
                success=bool(seed % 2),
                reason="time_limit",
                n_commands=0,
                data={},
            )
        )
    add_events(engine, trial_id, times, rng)
    return trial_id


def add_events(engine: Engine, trial_id: int, times, rng, *, chunk: int = 20000) -> None:
    kinds = rng.integers(0, len(TYPES), len(times))
    robots = rng.integers(1, 3, len(times))
    rows = []
    last_tick, position = -1, 0
    for t, k, r in zip(times, kinds, robots, strict=True):
        tick = round(float(t) * 10)
        position = position + 1 if tick == last_tick else 0
        last_tick = tick
        kind = TYPES[int(k)]
        human_sends = kind in ("inquire", "instruct")
        robot = f"R{int(r)}"
        rows.append(
            {
                "trial_id": trial_id,
                "tick": tick,
                "position": position,
                "time": tick / 10,
                "sender": "H" if human_sends else robot,
                "receiver": robot if human_sends else "H",
                "type": kind,
                "weight": 1.0,
                "text": "Status?" if kind == "inquire" else "Sure, I am going there.",
                "strategy": None,
                "data": {},
            }
        )
        if len(rows) >= chunk:
            with engine.begin() as conn:
                conn.execute(insert(RelationalEventRow), rows)
            rows = []
    if rows:
        with engine.begin() as conn:
            conn.execute(insert(RelationalEventRow), rows)


def fill(
    engine: Engine, *, participants: int, trials: int, events_per_trial: int, seed: int = 0
) -> int:
    """`participants` x `trials` main trials of `events_per_trial` events; the event count."""
    n = 0
    for p in range(participants):
        pid = add_participant(engine, p)
        for i in range(1, trials + 1):
            condition = "baseline" if i <= trials // 2 else "trust_preserved"
            add_trial(
                engine,
                pid,
                i,
                condition=condition,
                n_events=events_per_trial,
                seed=seed + p * 1000 + i,
            )
            n += events_per_trial
    return n
