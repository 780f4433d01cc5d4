"""The seam through which a study drives a running trial: :class:`TrialController`.

A trial room calls its controller on the event loop, in the tick that just ran:

- ``on_start(ctx)`` once, before the first tick;
- ``on_step(ctx, result)`` after every tick (``result`` is the engine's ``StepResult``);
- ``on_end(ctx, outcome)`` once, after the tick that reached the outcome.

Through the :class:`TrialContext` a controller may change a robot's autonomy or repair
strategies (``ctx.set_autonomy`` / ``ctx.set_repair``: control inputs, applied at the next tick
and logged like every input, so a replay reproduces them exactly, and recorded in
``autonomy_changes``) and store one trust-filter window per robot (``ctx.record_window``: a
``trust_windows`` row committed in the same transaction as the tick). Controllers must be fast
(they run inside the tick) and deterministic given the trial's history.

After a server restart under policy ``resume`` the room rebuilds the controller and replays the
trial through it with ``ctx.replaying`` true: what it sets and records during the replay is
already in the database and is dropped (except the controls it issues on the last replayed tick,
which were not yet applied).

:class:`WindowedController` cuts game time into the SPEC §3 windows ``(t_{k-1}, t_k]`` and calls
``on_window`` with each window's relational events: the hook the trust-preserved strategy needs.

A server knows its controllers by name through the :class:`ControllerRegistry` it is given
(``LiveManager(controllers=...)``; the web app passes the study's), so a restarted server can
rebuild them from ``trials.controller`` and ``trials.controller_config`` whatever was imported.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:
    from app.game.engine import Game
    from app.game.inputs import SetAutonomy, SetRepair
    from app.game.types import Outcome, StepResult
    from app.trust.events import RelationalEvent


class RoomPort(Protocol):
    """What a :class:`TrialContext` needs of its room (``app.live.rooms.room.TrialRoom`` has it)."""

    @property
    def trial_id(self) -> int: ...

    @property
    def token(self) -> str: ...

    @property
    def kind(self) -> str: ...

    @property
    def controller_config(self) -> dict[str, Any]: ...

    @property
    def game(self) -> Game: ...

    def enqueue_control(self, control: SetAutonomy | SetRepair) -> None:
        """Apply ``control`` at the next tick, logged like any input."""

    def record_window(self, **row: Any) -> None:
        """Store a ``trust_windows`` row with the current tick's rows."""


class TrialContext:
    """What a controller may see and do in its trial."""

    def __init__(self, room: RoomPort) -> None:
        self._room = room
        #: the trial is being replayed after a restart: windows are already stored
        self.replaying = False
        #: during a replay, drop control inputs (they are already logged)
        self.drop_controls = False

    @property
    def trial_id(self) -> int:
        return self._room.trial_id

    @property
    def token(self) -> str:
        return self._room.token

    @property
    def kind(self) -> str:
        return self._room.kind

    @property
    def config(self) -> dict[str, Any]:
        return self._room.controller_config

    @property
    def game(self) -> Game:
        """The engine (read it; change it only through ``set_autonomy`` / ``set_repair``)."""
        return self._room.game

    @property
    def tick(self) -> int:
        return self._room.game.tick

    @property
    def time(self) -> float:
        return self._room.game.time

    def set_autonomy(self, robot: str, level: float) -> None:
        """``robot``'s autonomy level from the next tick on (alpha = 1 - level)."""
        from app.game.inputs import SetAutonomy

        if not self.drop_controls:
            self._room.enqueue_control(SetAutonomy(robot, float(level)))

    def set_repair(self, robot: str, strategies: Iterable[str]) -> None:
        """The repair strategies ``robot`` deploys from the next tick on (empty: none)."""
        from app.game.inputs import SetRepair, repair_strategies

        if not self.drop_controls:
            self._room.enqueue_control(SetRepair(robot, repair_strategies(strategies)))

    def record_window(
        self,
        *,
        robot: str,
        window: int,
        t_start: float,
        t_end: float,
        posterior: Sequence[float],
        level: float | None = None,
        data: dict[str, Any] | None = None,
    ) -> None:
        """Store window ``window`` of ``robot``'s trust filter with this tick's rows."""
        if self.replaying:
            return
        self._room.record_window(
            robot=robot,
            window=window,
            t_start=t_start,
            t_end=t_end,
            posterior=[float(p) for p in posterior],
            level=None if level is None else float(level),
            data=data or {},
        )


@runtime_checkable
class TrialController(Protocol):
    def on_start(self, ctx: TrialContext) -> None: ...

    def on_step(self, ctx: TrialContext, result: StepResult) -> None: ...

    def on_end(self, ctx: TrialContext, outcome: Outcome) -> None: ...


class NullController:
    """Changes nothing: a trial at fixed autonomy (demo, practice, baseline SA)."""

    def on_start(self, ctx: TrialContext) -> None:
        pass

    def on_step(self, ctx: TrialContext, result: StepResult) -> None:
        pass

    def on_end(self, ctx: TrialContext, outcome: Outcome) -> None:
        pass


class WindowedController:
    """Calls :meth:`on_window` for each window ``(t_{k-1}, t_k]``, ``t_k = k * window``.

    An event at exactly ``t_k`` belongs to window ``k``; the last window ends at the outcome's
    time. Subclasses override ``on_window`` (and may extend the other hooks, calling super).
    """

    def __init__(self, window: float = 10.0) -> None:
        if not window > 0:
            raise ValueError(f"window must be positive, got {window!r}")
        self.window = float(window)
        self.k = 1  # the window being filled
        self.events: list[RelationalEvent] = []

    def on_start(self, ctx: TrialContext) -> None:
        pass

    def on_step(self, ctx: TrialContext, result: StepResult) -> None:
        self.events.extend(result.relational_events)
        t_end = self.k * self.window
        if result.outcome is None and result.time >= t_end - 1e-9:
            self._close(ctx, t_end)

    def on_end(self, ctx: TrialContext, outcome: Outcome) -> None:
        if outcome.time > (self.k - 1) * self.window + 1e-9 or self.events:
            self._close(ctx, outcome.time)

    def _close(self, ctx: TrialContext, t_end: float) -> None:
        k, t_start = self.k, (self.k - 1) * self.window
        events, self.events = self.events, []
        self.k += 1
        self.on_window(ctx, k, t_start, t_end, events)

    def on_window(
        self,
        ctx: TrialContext,
        k: int,
        t_start: float,
        t_end: float,
        events: list[RelationalEvent],
    ) -> None:
        """Window ``k`` = ``(t_start, t_end]`` closed with these relational events."""


ControllerFactory = Callable[[dict[str, Any]], TrialController]


class ControllerRegistry:
    """The trial controllers a server can build, by name; ``"none"`` is always one of them."""

    def __init__(self, factories: Mapping[str, ControllerFactory] | None = None) -> None:
        self._factories: dict[str, ControllerFactory] = {"none": lambda config: NullController()}
        for name, factory in (factories or {}).items():
            self.register(name, factory)

    def register(self, name: str, factory: ControllerFactory) -> None:
        """Make controller ``name`` available to the trials created or recovered from now on."""
        self._factories[name] = factory

    def make(self, name: str | None, config: dict[str, Any] | None = None) -> TrialController:
        """A new controller ``name`` with ``config``; ``KeyError`` for an unknown name."""
        if name is None:
            return NullController()
        try:
            factory = self._factories[name]
        except KeyError:
            raise KeyError(
                f"unknown trial controller {name!r}; registered: {self.names()}"
            ) from None
        return factory(dict(config or {}))

    def names(self) -> list[str]:
        return sorted(self._factories)


__all__ = [
    "ControllerFactory",
    "ControllerRegistry",
    "NullController",
    "RoomPort",
    "TrialContext",
    "TrialController",
    "WindowedController",
]
