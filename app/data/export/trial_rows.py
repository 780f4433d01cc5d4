"""Row builders of the per-trial files: trials, and, streamed one trial at a time through the
``(trial_id, tick, position)`` indexes, events, inputs, game events, windows, latent trust
and autonomy changes."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.data.export.schema import POSTERIOR_GRID
from app.data.export.scope import Row, Scope, as_json, joined, narrow, utc
from app.data.models import (
    AutonomyChange,
    GameEventRow,
    OutcomeRow,
    RelationalEventRow,
    Trial,
    TrialInput,
    TrustWindow,
)
from app.data.synthetic_models import LatentTrustRow


def trial_rows(s: Session, scope: Scope) -> Iterator[Row]:
    ids = {t.id for t in scope.trials}
    trials = {r.id: r for r in s.scalars(narrow(select(Trial), Trial.id, ids)) if r.id in ids}
    outcomes = {
        r.trial_id: r
        for r in s.scalars(narrow(select(OutcomeRow), OutcomeRow.trial_id, ids))
        if r.trial_id in ids
    }
    types: dict[int, Counter[str]] = {}
    for trial_id, kind, n in s.execute(
        narrow(
            select(RelationalEventRow.trial_id, RelationalEventRow.type, func.count()),
            RelationalEventRow.trial_id,
            ids,
        ).group_by(RelationalEventRow.trial_id, RelationalEventRow.type)
    ):
        types.setdefault(int(trial_id), Counter())[str(kind)] = int(n)
    for ref in scope.trials:
        t = trials[ref.id]
        o = outcomes.get(ref.id)
        kinds = types.get(ref.id, Counter())
        label = scope.info(ref.participant.study).labels.get(ref.condition or "")
        end = o.time if o is not None else t.time
        yield (
            ref.id,
            0.0,
            float(end),
            ref.participant.code,
            ref.phase,
            ref.condition,
            label,
            ref.strategy,
            ref.block,
            ref.index,
            ref.seed,
            t.status,
            t.status_reason,
            bool(o.success) if o is not None else None,
            o.reason if o is not None else None,
            float(o.time) if o is not None else None,
            kinds["inquire"] + kinds["instruct"],
            kinds["inquire"],
            kinds["instruct"],
            scope.counts["events"][ref.id],
            scope.counts["inputs"][ref.id],
            ref.replaces,
            t.replaced_by_id,
            t.replaced_by_id is not None,
            t.status == "invalid",
            float(t.paused_seconds or 0.0),
            utc(t.started_at),
            utc(t.ended_at),
            ref.participant.labels.get(ref.condition or "", label) if ref.condition else None,
        )


def _per_trial(s: Session, scope: Scope, table: str, query: Any, trial_column: Any):
    """Stream `query` trial by trial (skipping trials without rows)."""
    counts = scope.counts[table]
    conn = s.connection()  # Core rows: the ORM's row processing would double the cost
    for ref in scope.trials:
        if counts[ref.id]:
            yield ref, conn.execute(query.where(trial_column == ref.id))


def event_rows(s: Session, scope: Scope) -> Iterator[Row]:
    e = RelationalEventRow
    q = select(
        e.time, e.sender, e.receiver, e.type, e.weight, e.tick, e.position, e.text, e.strategy
    )
    q = q.order_by(e.tick, e.position, e.id)
    for ref, rows in _per_trial(s, scope, "events", q, e.trial_id):
        tid = ref.id
        for r in rows:
            yield (tid, *r)


def input_rows(s: Session, scope: Scope) -> Iterator[Row]:
    i = TrialInput
    q = select(
        i.tick,
        i.position,
        i.time,
        i.seq,
        i.source,
        i.kind,
        i.accepted,
        i.reason,
        i.payload,
        i.received_at,
    )
    q = q.order_by(i.tick, i.position, i.id)
    for ref, rows in _per_trial(s, scope, "inputs", q, i.trial_id):
        for r in rows:
            yield (ref.id, *r[:8], as_json(r[8]), utc(r[9]))


def game_event_rows(s: Session, scope: Scope) -> Iterator[Row]:
    g = GameEventRow
    q = select(g.tick, g.position, g.time, g.kind, g.actor, g.data).order_by(
        g.tick, g.position, g.id
    )
    for ref, rows in _per_trial(s, scope, "game_events", q, g.trial_id):
        for r in rows:
            yield (ref.id, *r[:5], as_json(r[5] or {}))


def window_rows(s: Session, scope: Scope) -> Iterator[Row]:
    w = TrustWindow
    q = select(w.robot, w.window, w.t_start, w.t_end, w.tick, w.posterior, w.level, w.data)
    q = q.order_by(w.window, w.robot)
    n = len(POSTERIOR_GRID)
    for ref, rows in _per_trial(s, scope, "windows", q, w.trial_id):
        for robot, k, t0, t1, tick, posterior, level, data in rows:
            data = data or {}
            post = [float(x) for x in posterior]
            if len(post) != n:
                raise ValueError(f"trial {ref.id} window {k}: posterior of {len(post)} points")
            yield (
                ref.id,
                robot,
                k,
                t0,
                t1,
                tick,
                *post,
                data.get("trust_mean"),
                level,
                data.get("autonomy"),
                data.get("derivative"),
                data.get("inflection"),
                data.get("period"),
                joined(data.get("repair"), "none"),
                data.get("condition_window"),
                data.get("n_events"),
            )


def latent_rows(s: Session, scope: Scope) -> Iterator[Row]:
    lt = LatentTrustRow
    q = select(lt.robot, lt.window, lt.t_start, lt.t_end, lt.trust_mean, lt.trust_end, lt.data)
    q = q.order_by(lt.window, lt.robot)
    for ref, rows in _per_trial(s, scope, "latent_trust", q, lt.trial_id):
        for robot, k, t0, t1, mean, end, data in rows:
            data = data or {}
            yield (ref.id, robot, k, t0, t1, mean, end, data.get("model"), data.get("seed"))


def autonomy_rows(s: Session, scope: Scope) -> Iterator[Row]:
    a = AutonomyChange
    q = select(a.tick, a.time, a.robot, a.level, a.repair, a.source).order_by(a.tick, a.robot, a.id)
    for ref, rows in _per_trial(s, scope, "autonomy", q, a.trial_id):
        seen: Counter[tuple[int, str]] = Counter()
        for tick, time, robot, level, repair, source in rows:
            seen[(tick, robot)] += 1
            yield (
                ref.id,
                tick,
                time,
                robot,
                seen[(tick, robot)],
                level,
                joined(repair, "none"),
                source,
            )


__all__ = [
    "autonomy_rows",
    "event_rows",
    "game_event_rows",
    "input_rows",
    "latent_rows",
    "trial_rows",
    "window_rows",
]
