"""Running a failed tick again: rebuilding a trial room's game and controller to the previous
tick.

A tick that fails (the engine, the controller or the encoding raised) stages nothing. The room
saves what a tick changes before stepping (a :class:`TickState`); on a failure
:class:`FailedTickRerun` has the room put that state back, rebuilds its game and controller from
the trial's seed and replays them through the applied inputs to the previous tick, and runs the
tick again without the participant's inputs (then without any), which are logged and acked as
not applied. It sees of the room only what :class:`RerunPort` names.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

from app.data.models import TrialStatus
from app.live.rooms.controller import RoomPort, TrialContext, TrialController
from app.live.rooms.encoding import MessageCache
from app.live.rooms.input_gate import Pending
from app.live.storage.writer import WriteSet

if TYPE_CHECKING:
    from app.game.engine import Game
    from app.game.inputs import Input


class TickState(NamedTuple):
    """What a tick changes in its room, saved before it runs (every tick: a named tuple is
    made in a third of a frozen dataclass's time)."""

    tick: int
    n_commands: int
    windows: list[dict[str, Any]]
    encoder_cache: MessageCache
    view_version: int
    view: dict[str, Any]
    last_checkpoint: int
    outcome: dict[str, Any] | None
    status: TrialStatus


class RerunPort(RoomPort, Protocol):
    """What a rerun needs of its room (``app.live.rooms.room.TrialRoom`` has it)."""

    @property
    def applied(self) -> list[tuple[int, list[Input]]]: ...

    @property
    def started(self) -> bool: ...

    def restore(self, saved: TickState, game: Game, controller: TrialController) -> TrialContext:
        """Put ``saved`` back with this game and controller; the controller's new context."""

    def refresh_view(self) -> None:
        """Take the whole view of the (rebuilt) game as the last one sent."""

    def run_tick(
        self,
        pending: list[Pending],
        not_applied: list[Pending],
        tick_start: float,
        *,
        reason: str = "",
        full: bool = False,
    ) -> WriteSet:
        """One tick applying ``pending``, logging ``not_applied`` as not applied."""


class FailedTickRerun:
    """Runs a room's failed tick again on a game and controller rebuilt by ``rebuild``."""

    def __init__(self, rebuild: Callable[[], tuple[Game, TrialController]]) -> None:
        self._rebuild = rebuild

    def run(
        self,
        room: RerunPort,
        pending: list[Pending],
        saved: TickState,
        tick_start: float,
        exc: Exception,
    ) -> WriteSet:
        """The tick again without the participant's inputs, then without any; raises the last
        failure if every try fails."""
        controls = [q for q in pending if q.seq is None]
        tries = [(controls, [q for q in pending if q.seq is not None]), ([], pending)]
        for i, (keep, drop) in enumerate(tries):
            if i and not drop:
                break
            self._restore(room, saved)
            try:
                return room.run_tick(keep, drop, tick_start, reason=type(exc).__name__, full=True)
            except Exception as again:
                exc = again
        raise exc

    def _restore(self, room: RerunPort, saved: TickState) -> None:
        """The room as it was before the failed tick, its game and controller rebuilt."""
        game, controller = self._rebuild()
        ctx = room.restore(saved, game, controller)
        by_tick = dict(room.applied)
        ctx.replaying = ctx.drop_controls = True  # their controls are logged or pending already
        try:
            if room.started:
                controller.on_start(ctx)
            while game.tick < saved.tick:
                controller.on_step(ctx, game.step(by_tick.get(game.tick + 1, [])))
        finally:
            ctx.replaying = ctx.drop_controls = False
        room.refresh_view()


__all__ = ["FailedTickRerun", "RerunPort", "TickState"]
