"""Running a failed tick again: the part of a trial room that rebuilds it to the previous tick.

A tick that fails (the engine, the controller or the encoding raised) stages nothing. The room
saves what a tick changes before stepping (:meth:`FailedTickRerun._save`); on a failure it is
restored, its game and controller are rebuilt from the trial's seed and replayed through the
applied inputs to the previous tick, and the tick runs again without the participant's inputs
(then without any), which are logged and acked as not applied.
"""

from __future__ import annotations

from typing import Any

from app.live.controller import TrialContext
from app.live.intake import Pending
from app.live.writer import WriteSet


class FailedTickRerun:
    """Mixed into :class:`app.live.room.TrialRoom`: it uses the room's state (``game``,
    ``controller``, ``applied``, ...) and its ``_step``; it imports nothing of the room."""

    def _save(self) -> tuple[Any, ...]:
        return (
            self.game.tick,
            self.n_commands,
            list(self._windows),
            self._encoder.cache,
            self._view_version,
            self.view,
            self._last_checkpoint,
            self.outcome,
            self.status,
        )

    def _step_again(
        self,
        pending: list[Pending],
        saved: tuple[Any, ...],
        tick_start: float,
        exc: Exception,
    ) -> WriteSet:
        controls = [q for q in pending if q.seq is None]
        tries = [(controls, [q for q in pending if q.seq is not None]), ([], pending)]
        for i, (keep, drop) in enumerate(tries):
            if i and not drop:
                break
            self._restore(saved)
            try:
                return self._step(keep, drop, tick_start, reason=type(exc).__name__, full=True)
            except Exception as again:
                exc = again
        raise exc

    def _restore(self, saved: tuple[Any, ...]) -> None:
        """The room as it was before the failed tick, its game and controller rebuilt."""
        (tick, self.n_commands, windows, self._encoder.cache, self._view_version, self.view,
         self._last_checkpoint, self.outcome, self.status) = saved  # fmt: skip
        self._windows = windows
        self.pending = []
        assert self._rebuild is not None
        game, controller = self._rebuild()
        self.game, self.controller = game, controller
        self.ctx = ctx = TrialContext(self)
        by_tick = dict(self.applied)
        ctx.replaying = ctx.drop_controls = True  # their controls are logged or pending already
        try:
            if self.started:
                controller.on_start(ctx)
            while game.tick < tick:
                controller.on_step(ctx, game.step(by_tick.get(game.tick + 1, [])))
        finally:
            ctx.replaying = ctx.drop_controls = False
        self._view_version, self.view, _ = game.human_view_patch(None)


__all__ = ["FailedTickRerun"]
