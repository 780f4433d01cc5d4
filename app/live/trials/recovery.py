"""Recovery after a restart: bring back the trials a previous server process left behind.

:func:`recover` takes every trial the database still lists as pending, running or paused and,
by the restart policy, replays it from its seed and logged inputs up to its last committed tick
(``resume``; it waits paused for its participant) or marks it interrupted and creates a clean
replacement with the same seed, settings and autonomy that the old token leads to (``replace``).
"""

from __future__ import annotations

import logging
from collections import defaultdict
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

from app.data.base import utcnow
from app.data.models import GameEventRow, RelationalEventRow, Trial, TrialStatus, TrialTransition
from app.data.repositories import trials as trials_repo
from app.live.refs import new_token
from app.live.rooms import messages as p
from app.live.storage.writer import WriteSet, write_sets
from app.trust.events import count_commands

if TYPE_CHECKING:
    from sqlalchemy import Engine
    from sqlalchemy.orm import Session, sessionmaker

    from app.live.rooms.room import TrialRoom
    from app.live.settings import LiveSettings

log = logging.getLogger(__name__)


class RecoveryHost(Protocol):
    """What recovery needs of the live manager (``app.live.manager.LiveManager`` has it)."""

    engine: Engine
    live: LiveSettings
    sessions: sessionmaker[Session]
    aliases: dict[str, str]
    rooms: dict[str, TrialRoom]

    def make_room(self, trial: Trial) -> TrialRoom: ...

    def build_room(self, trial: Trial) -> TrialRoom: ...


def recover(manager: RecoveryHost) -> None:
    """Bring back every trial a previous server process left pending, running or paused."""
    with manager.sessions() as s:
        trials = trials_repo.live_trials(s)
    for trial in trials:
        try:
            _recover_one(manager, trial)
        except Exception:
            log.exception("trial %s could not be recovered", trial.id)


def _recover_one(manager: RecoveryHost, trial: Trial) -> None:
    status = TrialStatus(trial.status)
    if status is TrialStatus.PENDING:
        manager.make_room(trial)
        return
    if manager.live.restart_policy == "replace":
        new = interrupt(manager, trial, "server restart (policy replace)")
        manager.make_room(new)
        manager.aliases[trial.token] = new.token
        return
    _room, ws = resume(manager, trial, "server restart")
    write_sets(manager.engine, [ws])


def resume(manager: RecoveryHost, trial: Trial, reason: str) -> tuple[TrialRoom, WriteSet]:
    """A room for ``trial`` replayed to its last committed tick and paused (invalid if the
    replay does not match the log); the transition rows to write with ``reason``."""
    room, problem = restore(manager, trial)
    manager.rooms[room.token] = room
    ws = settle(room, TrialStatus(trial.status), problem, reason)
    log.info("trial %s resumed at tick %s (%s: %s)", trial.id, room.game.tick, room.status, reason)
    return room, ws


def restore(manager: RecoveryHost, trial: Trial) -> tuple[TrialRoom, str | None]:
    """``trial``'s room rebuilt to its last committed tick, not yet registered with the manager,
    and the problem that makes it unusable (or None). Blocking (reads the log, replays the game):
    any thread, since nothing else can reach the room yet (a worker taking another's trial over
    runs it in its lease thread)."""
    room = manager.build_room(trial)
    if TrialStatus(trial.status) is TrialStatus.PENDING:
        return room, None
    return room, replay(manager, room, trial.tick)


def settle(room: TrialRoom, status: TrialStatus, problem: str | None, reason: str) -> WriteSet:
    """The rows that record a restored room's status (on the event loop, once registered): a
    running trial is paused until its participant reconnects, one that cannot be replayed is
    invalid, a paused one notes the event."""
    ws = WriteSet()
    if status is TrialStatus.PENDING:
        return ws
    if problem:
        room.status = TrialStatus.RUNNING if status is TrialStatus.RUNNING else status
        room.transition(TrialStatus.INVALID, f"{reason}: {problem}", ws)
    elif status is TrialStatus.RUNNING:
        room.transition(TrialStatus.PAUSED, reason, ws)
    else:
        ws.insert(
            TrialTransition,
            {
                "trial_id": room.trial_id,
                "tick": room.game.tick,
                "from_status": str(status),
                "to_status": str(status),
                "reason": reason,
                "at": utcnow(),
            },
        )
    return ws


def interrupt(
    manager: RecoveryHost,
    trial: Trial,
    reason: str,
    *,
    also: Callable[[Session], None] | None = None,
) -> Trial:
    """Mark ``trial`` interrupted and write its clean replacement (same seed, settings and
    autonomy) in one transaction, so no reader ever finds it interrupted with no replacement to
    lead to, and a crash leaves it as it was; ``also(session)`` joins that transaction (a worker
    gives the old trial's lease up in it). The new trial (blocking: at start-up, in the writer
    thread or in the lease thread)."""
    now = utcnow()
    with manager.sessions.begin() as s:
        trials_repo.mark_interrupted(
            s, trial.id, tick=trial.tick, from_status=trial.status, reason=reason, at=now
        )
        fields = trials_repo.trial_fields(trial)
        new = trials_repo.insert_trial(s, fields, token=new_token(), replaces_id=trial.id)
        if also is not None:
            also(s)
    log.info("trial %s interrupted (%s); replaced by trial %s", trial.id, reason, new.id)
    return new


def replay(manager: RecoveryHost, room: TrialRoom, until_tick: int) -> str | None:
    """Re-run ``room``'s trial from its logged inputs to ``until_tick``; a problem or None."""
    from app.game.inputs import restore_input

    with manager.sessions() as s:
        rows = trials_repo.logged_inputs(s, room.trial_id, until_tick=until_tick)
        n_rel = trials_repo.count_rows(s, RelationalEventRow, room.trial_id, until_tick=until_tick)
        n_game = trials_repo.count_rows(s, GameEventRow, room.trial_id, until_tick=until_tick)
    by_tick: dict[int, list[Any]] = defaultdict(list)
    for row in rows:
        if not (row.reason or "").startswith(p.NOT_APPLIED):  # those changed nothing
            by_tick[row.tick].append(restore_input(row.payload))
        if row.seq is not None:
            room.acks[row.seq] = p.AckMessage(
                seq=row.seq, tick=row.tick, accepted=row.accepted, reason=row.reason
            )
            room.last_seq = max(room.last_seq, row.seq)
    room.applied = sorted(by_tick.items())
    ctx, game = room.ctx, room.game
    ctx.replaying = True
    ctx.drop_controls = until_tick > 0
    room.started = True
    room.controller.on_start(ctx)
    rel = gev = 0
    try:
        while game.tick < until_tick:
            ctx.drop_controls = game.tick + 1 < until_tick
            result = game.step(by_tick.get(game.tick + 1, []))
            rel += len(result.messages)
            gev += len(result.game_events)
            room.n_commands += count_commands(m.event for m in result.messages)
            room.controller.on_step(ctx, result)
            if result.outcome is not None:
                return f"the replay reached the outcome at tick {result.tick}"
    finally:
        ctx.replaying = False
        ctx.drop_controls = False
    room.replayed()
    if (rel, gev) != (n_rel, n_game):
        return (
            f"replay diverged from the log ({rel} relational and {gev} game events "
            f"replayed, {n_rel} and {n_game} logged)"
        )
    return None


__all__ = ["RecoveryHost", "interrupt", "recover", "replay", "restore", "resume", "settle"]
