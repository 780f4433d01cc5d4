"""Queries on trials and their logged rows."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from datetime import datetime
from typing import Any, NamedTuple

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.data.base import utcnow
from app.data.models import (
    LIVE_STATUSES,
    AutonomyChange,
    GameEventRow,
    OutcomeRow,
    RelationalEventRow,
    Trial,
    TrialInput,
    TrialStatus,
    TrialTransition,
    TrustWindow,
)

#: a trial is replaced at most once per server restart; a longer chain is a broken database
MAX_REPLACEMENTS = 16
#: statuses of a trial that is over
CLOSED_STATUSES = (str(TrialStatus.ENDED), str(TrialStatus.INVALID), str(TrialStatus.INTERRUPTED))


class ReplacementChainError(RuntimeError):
    """A trial's replaced-by chain is longer than :data:`MAX_REPLACEMENTS` (or loops)."""


def latest_trial(session: Session, trial: Trial, *, max_hops: int = MAX_REPLACEMENTS) -> Trial:
    """The trial that stands for ``trial`` now: it, or the last of its replacements.

    Under the restart policy ``replace`` an interrupted trial points to the clean trial that
    replaced it (``replaced_by_id``); every reader of a participant's trial follows that chain.
    """
    hops = 0
    while trial.replaced_by_id is not None:
        if hops >= max_hops:
            raise ReplacementChainError(
                f"trial {trial.id}: more than {max_hops} replacements (a loop in replaced_by_id?)"
            )
        nxt = session.get(Trial, trial.replaced_by_id)
        if nxt is None:  # a foreign key makes this impossible; stop at the last one found
            break
        trial = nxt
        hops += 1
    return trial


def latest_trial_by_id(session: Session, trial_id: int) -> Trial | None:
    trial = session.get(Trial, trial_id)
    return latest_trial(session, trial) if trial is not None else None


def trial_by_token(session: Session, token: str) -> Trial | None:
    return session.scalar(select(Trial).where(Trial.token == token))


def outcome_of(session: Session, trial_id: int) -> OutcomeRow | None:
    return session.scalar(select(OutcomeRow).where(OutcomeRow.trial_id == trial_id))


def count_rows(
    session: Session, model: Any, trial_id: int, *, until_tick: int | None = None
) -> int:
    """How many rows of ``model`` (a per-trial log table) trial ``trial_id`` has."""
    query = select(func.count()).select_from(model).where(model.trial_id == trial_id)
    if until_tick is not None:
        query = query.where(model.tick <= until_tick)
    return int(session.scalar(query) or 0)


def count_game_events(session: Session, trial_id: int, kind: str) -> int:
    """How many game events of ``kind`` trial ``trial_id`` logged."""
    return int(
        session.scalar(
            select(func.count())
            .select_from(GameEventRow)
            .where(GameEventRow.trial_id == trial_id, GameEventRow.kind == kind)
        )
        or 0
    )


class GameEventBrief(NamedTuple):
    time: float
    kind: str
    actor: str | None
    data: dict[str, Any]


def game_events_of_kinds(
    session: Session, trial_id: int, kinds: Iterable[str]
) -> list[GameEventBrief]:
    """The trial's game events of ``kinds`` in log order (time, kind, actor, data)."""
    rows = session.execute(
        select(GameEventRow.time, GameEventRow.kind, GameEventRow.actor, GameEventRow.data)
        .where(GameEventRow.trial_id == trial_id)
        .where(GameEventRow.kind.in_(tuple(kinds)))
        .order_by(GameEventRow.tick, GameEventRow.position)
    )
    return [GameEventBrief(float(t), k, a, d or {}) for t, k, a, d in rows]


def live_trials(session: Session) -> Sequence[Trial]:
    """Trials the database lists as pending, running or paused (a restart brings them back)."""
    return session.scalars(
        select(Trial).where(Trial.status.in_([str(x) for x in LIVE_STATUSES])).order_by(Trial.id)
    ).all()


def live_among(session: Session, trial_ids: Iterable[int]) -> list[int]:
    """The ids of ``trial_ids`` whose trial is still pending, running or paused."""
    return list(
        session.scalars(
            select(Trial.id).where(Trial.id.in_(list(trial_ids)), Trial.status.in_(LIVE_STATUSES))
        )
    )


def live_count_of_kind(session: Session, kind: str) -> int:
    """How many trials of ``kind`` are pending, running or paused."""
    return int(
        session.scalar(
            select(func.count())
            .select_from(Trial)
            .where(Trial.kind == kind, Trial.status.in_(LIVE_STATUSES))
        )
        or 0
    )


def logged_inputs(session: Session, trial_id: int, *, until_tick: int) -> Sequence[TrialInput]:
    """The trial's inputs up to ``until_tick``, in the order they were applied."""
    return session.scalars(
        select(TrialInput)
        .where(TrialInput.trial_id == trial_id, TrialInput.tick <= until_tick)
        .order_by(TrialInput.tick, TrialInput.position)
    ).all()


def inputs_from(session: Session, trial_id: int, source: str) -> Sequence[TrialInput]:
    """The trial's inputs sent by ``source`` (an :class:`~app.data.models.InputSource`), in the
    order they were applied."""
    return session.scalars(
        select(TrialInput)
        .where(TrialInput.trial_id == trial_id, TrialInput.source == source)
        .order_by(TrialInput.tick, TrialInput.position)
    ).all()


def trial(session: Session, trial_id: int) -> Trial | None:
    return session.get(Trial, trial_id)


def relational_events(
    session: Session, trial_id: int, *, after_id: int = 0, until_tick: int | None = None
) -> Sequence[RelationalEventRow]:
    """The trial's relational events in log order (of id over ``after_id``, up to a tick)."""
    query = select(RelationalEventRow).where(RelationalEventRow.trial_id == trial_id)
    if after_id:
        query = query.where(RelationalEventRow.id > after_id)
    if until_tick is not None:
        query = query.where(RelationalEventRow.tick <= until_tick)
    return session.scalars(
        query.order_by(RelationalEventRow.tick, RelationalEventRow.position)
    ).all()


def game_events(session: Session, trial_id: int, *, until_tick: int) -> Sequence[GameEventRow]:
    """The trial's game events up to ``until_tick``, in log order."""
    return session.scalars(
        select(GameEventRow)
        .where(GameEventRow.trial_id == trial_id, GameEventRow.tick <= until_tick)
        .order_by(GameEventRow.tick, GameEventRow.position)
    ).all()


def autonomy_changes(
    session: Session, trial_id: int, *, until_tick: int | None = None
) -> Sequence[AutonomyChange]:
    """The trial's autonomy changes (the initial levels first), in log order."""
    query = select(AutonomyChange).where(AutonomyChange.trial_id == trial_id)
    if until_tick is not None:
        query = query.where(AutonomyChange.tick <= until_tick)
    return session.scalars(query.order_by(AutonomyChange.tick, AutonomyChange.id)).all()


def trust_windows(session: Session, trial_id: int, *, after_id: int = 0) -> Sequence[TrustWindow]:
    """The trial's trust-filter windows of id over ``after_id``, in the order recorded."""
    return session.scalars(
        select(TrustWindow)
        .where(TrustWindow.trial_id == trial_id, TrustWindow.id > after_id)
        .order_by(TrustWindow.id)
    ).all()


def trust_windows_until(
    session: Session, trial_id: int, *, until_tick: int
) -> Sequence[TrustWindow]:
    """The trial's trust-filter windows up to ``until_tick``, by tick."""
    return session.scalars(
        select(TrustWindow)
        .where(TrustWindow.trial_id == trial_id, TrustWindow.tick <= until_tick)
        .order_by(TrustWindow.tick, TrustWindow.id)
    ).all()


def last_window(session: Session, trial_id: int, robot: str) -> TrustWindow | None:
    """The newest trust-filter window of ``robot`` in the trial."""
    return session.scalar(
        select(TrustWindow)
        .where(TrustWindow.trial_id == trial_id, TrustWindow.robot == robot)
        .order_by(TrustWindow.window.desc())
        .limit(1)
    )


def insert_trial(
    session: Session, fields: dict[str, Any], *, token: str, replaces_id: int | None = None
) -> Trial:
    """A new pending trial with its initial autonomy rows and first transition.

    ``fields`` are the trial's columns (seed, settings, autonomy, repair, session_id, kind, label,
    controller, controller_config). With ``replaces_id`` the old trial is linked to the new one.
    """
    old = session.get(Trial, replaces_id) if replaces_id is not None else None
    if replaces_id is not None and old is None:
        raise LookupError(f"trial {replaces_id} to replace does not exist")
    trial = Trial(
        token=token,
        status=str(TrialStatus.PENDING),
        tick=0,
        time=0.0,
        paused_seconds=0.0,
        replaces_id=replaces_id,
        **fields,
    )
    session.add(trial)
    session.flush()
    for robot, level in fields["autonomy"].items():
        session.add(
            AutonomyChange(
                trial_id=trial.id,
                tick=0,
                time=0.0,
                robot=robot,
                level=float(level),
                repair=fields["repair"].get(robot, []),
                source="initial",
            )
        )
    session.add(
        TrialTransition(
            trial_id=trial.id,
            tick=0,
            from_status=None,
            to_status=str(TrialStatus.PENDING),
            reason="created" if replaces_id is None else f"replaces trial {replaces_id}",
            at=utcnow(),
        )
    )
    if old is not None:
        old.replaced_by_id = trial.id
    return trial


def mark_interrupted(
    session: Session,
    trial_id: int,
    *,
    tick: int,
    from_status: str,
    reason: str,
    at: datetime,
) -> None:
    """Trial ``trial_id`` interrupted at ``at`` (its status reason: ``reason`` up to a
    parenthesis), with its transition from ``from_status`` at ``tick``; LookupError if there is
    no such trial."""
    row = session.get(Trial, trial_id)
    if row is None:
        raise LookupError(f"trial {trial_id} to interrupt does not exist")
    row.status = str(TrialStatus.INTERRUPTED)
    row.status_reason = reason.split(" (")[0]
    row.ended_at = at
    session.add(
        TrialTransition(
            trial_id=trial_id,
            tick=tick,
            from_status=from_status,
            to_status=str(TrialStatus.INTERRUPTED),
            reason=reason,
            at=at,
        )
    )


def trial_fields(trial: Trial) -> dict[str, Any]:
    """The columns that recreate ``trial`` exactly (a replacement has the same)."""
    return {
        "seed": trial.seed,
        "settings": trial.settings,
        "autonomy": trial.autonomy,
        "repair": trial.repair,
        "session_id": trial.session_id,
        "kind": trial.kind,
        "label": trial.label,
        "controller": trial.controller,
        "controller_config": trial.controller_config,
        "on_disconnect": trial.on_disconnect,
    }


def trial_summary(session: Session, trial: Trial) -> dict[str, Any]:
    """The JSON status of a trial (``GET /api/trials/{token}``), from committed rows."""
    outcome = outcome_of(session, trial.id)
    replaced_by = session.get(Trial, trial.replaced_by_id) if trial.replaced_by_id else None
    return {
        "token": trial.token,
        "status": trial.status,
        "status_reason": trial.status_reason,
        "kind": trial.kind,
        "seed": trial.seed,
        "autonomy": trial.autonomy,
        "tick": trial.tick,
        "time": trial.time,
        "n_inputs": count_rows(session, TrialInput, trial.id),
        "n_relational_events": count_rows(session, RelationalEventRow, trial.id),
        "n_game_events": count_rows(session, GameEventRow, trial.id),
        "outcome": outcome.data if outcome is not None else None,
        "replaced_by": replaced_by.token if replaced_by is not None else None,
    }


__all__ = [
    "CLOSED_STATUSES",
    "MAX_REPLACEMENTS",
    "GameEventBrief",
    "ReplacementChainError",
    "autonomy_changes",
    "count_game_events",
    "count_rows",
    "game_events",
    "game_events_of_kinds",
    "inputs_from",
    "insert_trial",
    "last_window",
    "latest_trial",
    "latest_trial_by_id",
    "live_among",
    "live_count_of_kind",
    "live_trials",
    "logged_inputs",
    "mark_interrupted",
    "outcome_of",
    "relational_events",
    "trial",
    "trial_by_token",
    "trial_fields",
    "trial_summary",
    "trust_windows",
    "trust_windows_until",
]
