"""Row builders of the per-trial files: trials, and, streamed one trial at a time, events,
inputs, game events, windows, latent trust, autonomy changes and idle exposures (each game
replayed from its seed and inputs, :func:`exposure_table`).

Each ``*_table`` function is pure: it turns the named records the export's repositories read
(:mod:`app.data.repositories.exports`, :mod:`app.data.repositories.export_logs`) into the
file's rows. The ``*_rows(s, scope)`` functions read those records from the export's snapshot
and hand them over.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any, TypeVar

from sqlalchemy.orm import Session

from app.autonomy.seen import SEEN_EVENT_KINDS, replay_exposures, seen_outcomes
from app.constants import ROBOTS
from app.data.export.schema import POSTERIOR_GRID
from app.data.export.scope import Row, Scope, TrialRef, as_json, in_columns, joined, utc
from app.data.export.trial_columns import TRIALS
from app.data.models import OutcomeRow, Trial
from app.data.repositories import export_logs as logs
from app.data.repositories import exports
from app.game.stored import applied_inputs, build_game

R = TypeVar("R")
#: a trial and its log rows of one table
Logs = Iterable[tuple[TrialRef, Iterable[R]]]


def per_trial(
    scope: Scope, table: str, read: Callable[[int], Iterable[R]]
) -> Iterator[tuple[TrialRef, Iterable[R]]]:
    """The scope's trials with their rows of ``table`` (read one trial at a time, when asked;
    trials without rows skipped)."""
    counts = scope.counts[table]
    for ref in scope.trials:
        if counts[ref.id]:
            yield ref, read(ref.id)


# -- trials ------------------------------------------------------------------------------------
def trial_rows(s: Session, scope: Scope) -> Iterator[Row]:
    ids = {t.id for t in scope.trials}
    return trial_table(
        scope, exports.trials(s, ids), exports.outcomes(s, ids), exports.event_types(s, ids)
    )


def trial_table(
    scope: Scope,
    trials: Mapping[int, Trial],
    outcomes: Mapping[int, OutcomeRow],
    types: Mapping[int, Counter[str]],
) -> Iterator[Row]:
    """One row per trial of the scope (``types``: its relational events per type)."""
    for ref in scope.trials:
        t = trials[ref.id]
        o = outcomes.get(ref.id)
        kinds = types.get(ref.id, Counter())
        label = scope.info(ref.participant.study).labels.get(ref.condition or "")
        end = o.time if o is not None else t.time
        row = {
            "trial": ref.id,
            "start": 0.0,
            "end": float(end),
            "participant": ref.participant.code,
            "phase": ref.phase,
            "condition": ref.condition,
            "condition_label": label,
            "strategy": ref.strategy,
            "block": ref.block,
            "index": ref.index,
            "seed": ref.seed,
            "status": t.status,
            "status_reason": t.status_reason,
            "success": bool(o.success) if o is not None else None,
            "outcome_reason": o.reason if o is not None else None,
            "duration": float(o.time) if o is not None else None,
            "commands": kinds["inquire"] + kinds["instruct"],
            "inquire": kinds["inquire"],
            "instruct": kinds["instruct"],
            "events": scope.counts["events"][ref.id],
            "inputs": scope.counts["inputs"][ref.id],
            "replaces": ref.replaces,
            "replaced_by": t.replaced_by_id,
            "replaced": t.replaced_by_id is not None,
            "invalid": t.status == "invalid",
            "paused_seconds": float(t.paused_seconds or 0.0),
            "created_at": utc(t.created_at),
            "started_at": utc(t.started_at),
            "ended_at": utc(t.ended_at),
            "team_label": (
                ref.participant.labels.get(ref.condition or "", label) if ref.condition else None
            ),
        }
        yield in_columns(TRIALS.header, row)


# -- the per-trial logs ------------------------------------------------------------------------
def event_rows(s: Session, scope: Scope) -> Iterator[Row]:
    return event_table(per_trial(scope, "events", lambda tid: logs.events(s, tid)))


def event_table(rows: Logs[logs.EventRecord]) -> Iterator[Row]:
    for ref, records in rows:
        tid = ref.id
        for r in records:
            yield (tid, *r)


def input_rows(s: Session, scope: Scope) -> Iterator[Row]:
    return input_table(per_trial(scope, "inputs", lambda tid: logs.inputs(s, tid)))


def input_table(rows: Logs[logs.InputRecord]) -> Iterator[Row]:
    for ref, records in rows:
        for r in records:
            yield (ref.id, *r[:8], as_json(r.payload), utc(r.received_at))


def game_event_rows(s: Session, scope: Scope) -> Iterator[Row]:
    return game_event_table(per_trial(scope, "game_events", lambda tid: logs.game_events(s, tid)))


def game_event_table(rows: Logs[logs.GameEventRecord]) -> Iterator[Row]:
    for ref, records in rows:
        for r in records:
            yield (ref.id, *r[:5], as_json(r.data or {}))


def window_rows(s: Session, scope: Scope) -> Iterator[Row]:
    return window_table(per_trial(scope, "windows", lambda tid: logs.windows(s, tid)))


def window_table(rows: Logs[logs.WindowRecord]) -> Iterator[Row]:
    n = len(POSTERIOR_GRID)
    for ref, records in rows:
        for w in records:
            data = w.data or {}
            post = [float(x) for x in w.posterior]
            if len(post) != n:
                raise ValueError(
                    f"trial {ref.id} window {w.window}: posterior of {len(post)} points"
                )
            yield (
                ref.id,
                w.robot,
                w.window,
                w.t_start,
                w.t_end,
                w.tick,
                *post,
                data.get("trust_mean"),
                w.level,
                data.get("autonomy"),
                data.get("derivative"),
                data.get("inflection"),
                data.get("period"),
                joined(data.get("repair"), "none"),
                data.get("condition_window"),
                data.get("n_events"),
            )


def latent_rows(s: Session, scope: Scope) -> Iterator[Row]:
    return latent_table(per_trial(scope, "latent_trust", lambda tid: logs.latent_trust(s, tid)))


def latent_table(rows: Logs[logs.LatentRecord]) -> Iterator[Row]:
    for ref, records in rows:
        for r in records:
            data = r.data or {}
            yield (ref.id, *r[:6], data.get("model"), data.get("seed"))


def autonomy_rows(s: Session, scope: Scope) -> Iterator[Row]:
    return autonomy_table(per_trial(scope, "autonomy", lambda tid: logs.autonomy(s, tid)))


def autonomy_table(rows: Logs[logs.AutonomyRecord]) -> Iterator[Row]:
    for ref, records in rows:
        seen: Counter[tuple[int, str]] = Counter()
        for a in records:
            seen[(a.tick, a.robot)] += 1
            yield (
                ref.id,
                a.tick,
                a.time,
                a.robot,
                seen[(a.tick, a.robot)],
                a.level,
                joined(a.repair, "none"),
                a.source,
            )


# -- what the view showed: outcomes, idle exposures (replayed) -----------------------------------------------------------------


def outcome_rows(s: Session, scope: Scope) -> Iterator[Row]:
    return outcome_table(
        per_trial(
            scope,
            "game_events",
            lambda tid: logs.game_events_of_kinds(s, tid, SEEN_EVENT_KINDS),
        )
    )


def outcome_table(rows: Logs[logs.KindEventRecord]) -> Iterator[Row]:
    """The outcomes each trial's game events show (app.autonomy.seen.seen_outcomes)."""
    for ref, records in rows:
        code = ref.participant.code
        seen = seen_outcomes(((r.time, r.kind, r.actor, r.data or {}) for r in records), ROBOTS)
        for o in seen:
            yield (ref.id, o.time, o.robot, o.kind, code)


def exposure_rows(s: Session, scope: Scope) -> Iterator[Row]:
    groundings = exports.groundings(s, {p.id for p in scope.participants})
    return exposure_table(
        ((ref, logs.game(s, ref.id), logs.applied_inputs(s, ref.id)) for ref in scope.trials),
        scope.notes.append,
        {pid: _idle_window(g) for pid, g in groundings.items()},
    )


def _live_window(g: logs.GameRecord) -> float | None:
    """The window of the trial's live trust filter (a study game's), else None."""
    if g.controller != "study":
        return None
    window = ((g.controller_config or {}).get("trust") or {}).get("window")
    return float(window) if window else None


def _idle_window(grounding: Any) -> float | None:
    """The window the practice grounding cut its replayed idle stretches at (None: it read no
    idle time, or was stored before it cut them)."""
    window = grounding.get("idle_window") if isinstance(grounding, dict) else None
    return float(window) if window else None


def exposure_table(
    games: Iterable[tuple[TrialRef, logs.GameRecord | None, Iterable[logs.AppliedInput]]],
    on_problem: Callable[[str], None] | None = None,
    practice_windows: Mapping[int, float | None] | None = None,
) -> Iterator[Row]:
    """Each trial's idle stretches (app.autonomy.seen.replay_exposures): its game replayed from
    its columns and applied inputs to its outcome, or to its last committed tick without one;
    a study game's cut at its live filter's window ends too (its controller configuration's
    ``trust.window``), as the live controller cut them, and a practice game at the window
    its participant's grounding cut it at (`practice_windows`: participant id -> the
    grounding's ``idle_window``), as the grounding's fit read it.
    A trial whose replay does not end at its stored outcome's tick (the log and the game
    disagree: what the export would write is not what the participant saw), or that cannot be
    replayed (its settings or an input this version refuses), gets no rows, and `on_problem`
    is told why (the codebook lists it)."""
    for ref, g, inputs in games:
        if g is None:
            continue
        until = max(int(g.tick), int(g.outcome_tick or 0))
        try:
            game = build_game(g._asdict())
            window = _live_window(g)
            if window is None and ref.phase == "practice":
                window = (practice_windows or {}).get(ref.participant.id)
            exposures = replay_exposures(
                game, applied_inputs(inputs), until_tick=until, window=window
            )
        except ValueError as exc:  # settings or an input this version cannot read
            if on_problem is not None:
                why = (str(exc).splitlines() or [type(exc).__name__])[0]
                on_problem(
                    f"exposures.csv has no rows of trial {ref.id}: it cannot be replayed ({why})"
                )
            continue
        reached = game.outcome.tick if game.outcome is not None else None
        if g.outcome_tick is not None and reached != g.outcome_tick:
            if on_problem is not None:
                ended = f"with an outcome at tick {reached}" if reached else "without an outcome"
                on_problem(
                    f"exposures.csv has no rows of trial {ref.id}: its replay ended {ended}, "
                    f"the stored outcome is at tick {g.outcome_tick}"
                )
            continue
        code = ref.participant.code
        for x in exposures:
            yield (ref.id, x.time, x.robot, x.seconds, code)


__all__ = [
    "autonomy_rows",
    "autonomy_table",
    "event_rows",
    "event_table",
    "exposure_rows",
    "exposure_table",
    "game_event_rows",
    "game_event_table",
    "input_rows",
    "input_table",
    "latent_rows",
    "latent_table",
    "outcome_rows",
    "outcome_table",
    "per_trial",
    "trial_rows",
    "trial_table",
    "window_rows",
    "window_table",
]
