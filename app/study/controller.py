"""The study's trial controller: the live trust filter and the condition's strategy in a room.

Registered with the live server as ``"study"``. Its whole configuration is JSON in
``trials.controller_config`` (so a restarted server rebuilds it exactly):

    {"strategy": "baseline" | "trust_preserved", "theta": {...}, "reported": {"R1": g, ...},
     "trust": TrustModelSettings dump, "autonomy": AutonomySettings dump,
     "state": LoopState dump (carry-over from the condition's previous trial), "trial": "...",
     "trust_source": null | {"kind": "constant", "value": g | null} | {"kind": "latent", "key": k},
     "dynamics": the participant's trust-dynamics parameters (only with trust.model trust-dynamics)}

`trust_source` (absent or null: the filter, SPEC §4) drives the strategy from elsewhere while
the filter still runs and is stored: a constant (`value`, or null for the trust reported after
practice) — no inference — or the latent trust a simulated participant registered under `key`
with `register_latent` (only in the process that simulates it: `sartrust simulate`).

At every window end (the live room's `WindowedController` cuts the SPEC §3 windows) it feeds
the window's relational events to the `AutonomyLoop`, stores each robot's window (posterior,
trust level and, in ``data``, D_k, period, autonomy, repair, the carry-over bookkeeping), and
in the trust-preserved condition sets the robot's autonomy and repair strategies from the next
tick on. Baseline trials run the same filter and store the same rows but change nothing.

With ``trust.model: trust-dynamics`` the controller also hands the loop what the view showed the
robots do (the tick's game events, app.autonomy.seen), stores the 21-point posterior in the
window's ``data.posterior21`` and, on a trial's last window, the filter's whole state per robot
in ``data.dynamics_state`` (what the condition's next trial continues from).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from app.autonomy.dynamics_live import LiveDynamics
from app.autonomy.loop import AutonomyLoop, LevelSource, LoopState, WindowOutcome
from app.autonomy.seen import IdleWatch, seen_outcome
from app.live.rooms.controller import ControllerRegistry, TrialContext, WindowedController
from app.study.protocol import AutonomySettings, TrustModelSettings
from app.trust.errors import TrustModelError

log = logging.getLogger(__name__)

NAME = "study"

#: the trust sources a simulated study may drive the strategy from (`sartrust simulate`)
TRUST_SOURCES = ("filter", "latent", "constant")

#: latent trust of simulated participants, by key: (robot, time in the trial) -> trust
_LATENT: dict[str, LevelSource] = {}


def register_latent(key: str, source: LevelSource) -> Callable[[], None]:
    """Make `source` the latent trust of `key` for its trials; returns the unregistering call."""
    _LATENT[key] = source

    def unregister() -> None:
        _LATENT.pop(key, None)

    return unregister


def level_source(config: dict[str, Any]) -> LevelSource | None:
    """The strategy's trust source a controller configuration names (None: the filter)."""
    spec = config.get("trust_source")
    if not spec or spec.get("kind") == "filter":
        return None
    kind = spec.get("kind")
    if kind == "constant":
        value = spec.get("value")
        levels = (
            dict.fromkeys(config["reported"], float(value))
            if value is not None
            else {r: float(g) for r, g in config["reported"].items()}
        )
        return lambda robot, t: levels[robot]
    if kind == "latent":
        key = str(spec.get("key"))
        if key not in _LATENT:
            raise ValueError(f"no latent trust registered for {key!r} (only a simulation has it)")
        return _LATENT[key]
    raise ValueError(f"unknown trust source {kind!r}; known: {list(TRUST_SOURCES)}")


def controller_config(
    *,
    strategy: str,
    theta: dict[str, float],
    reported: dict[str, float],
    trust: TrustModelSettings,
    autonomy: AutonomySettings,
    state: LoopState | None,
    trial: str,
    trust_source: dict[str, Any] | None = None,
    dynamics: dict[str, Any] | None = None,
) -> dict[str, Any]:
    extra: dict[str, Any] = {"trust_source": trust_source} if trust_source else {}
    if dynamics is not None:
        extra["dynamics"] = dict(dynamics)
    return {
        **extra,
        "strategy": strategy,
        "theta": dict(theta),
        "reported": dict(reported),
        "trust": trust.model_dump(mode="json"),
        "autonomy": autonomy.model_dump(mode="json"),
        "state": (state or LoopState()).to_dict(),
        "trial": trial,
    }


def build_loop(config: dict[str, Any]) -> AutonomyLoop:
    return AutonomyLoop(
        strategy=config["strategy"],
        theta=config["theta"],
        reported=config["reported"],
        trust_settings=TrustModelSettings.model_validate(config["trust"]),
        autonomy_settings=AutonomySettings.model_validate(config["autonomy"]),
        state=LoopState.from_dict(config.get("state")),
        trial=str(config.get("trial", "1")),
        level_source=level_source(config),
        dynamics=config.get("dynamics"),
    )


class StudyController(WindowedController):
    def __init__(self, config: dict[str, Any]) -> None:
        self.config = config
        self.loop = build_loop(config)
        super().__init__(window=self.loop.window_length)
        self.acts = config["strategy"] != "baseline"  # adapts autonomy, repairs, or both
        self._last = False
        self.failed: str | None = None
        self._dynamics = isinstance(self.loop.filter, LiveDynamics)
        self.outcomes: list[Any] = []  # the outcomes the view showed in the open window
        # the robots the view shows idle, when the model reads them (a drain rate above 0)
        params = getattr(self.loop.filter, "params", None)
        drains = self._dynamics and float(getattr(params, "drain", 0.0)) > 0
        self.idle: IdleWatch | None = IdleWatch(self.loop.robots) if drains else None

    def on_start(self, ctx: TrialContext) -> None:
        if self.acts:
            self._apply(ctx, {r: d for r, d in self.loop.start.items()})

    def on_step(self, ctx: TrialContext, result: Any) -> None:
        if self._dynamics:  # before the window this tick may close
            robots = self.loop.robots
            for e in result.game_events:
                self.outcomes.extend(seen_outcome(e.time, e.kind, e.actor, e.data, robots))
            if self.idle is not None and ctx.game.outcome is None:
                self.idle.see(ctx.game.human_view())
        super().on_step(ctx, result)

    def on_end(self, ctx: TrialContext, outcome: Any) -> None:
        self._last = True
        super().on_end(ctx, outcome)

    def on_window(
        self, ctx: TrialContext, k: int, t_start: float, t_end: float, events: list[Any]
    ) -> None:
        if self.failed:
            return
        seen, self.outcomes = self.outcomes, []
        idle = self.idle.take(t_end) if self.idle is not None else []
        try:
            self.loop.add(events, seen, idle)
            outcomes = self.loop.close_window(t_end, last=self._last)
        except (TrustModelError, ValueError, ArithmeticError) as exc:
            # The filter cannot go on (e.g. an overflow with an extreme theta): keep the robots
            # as they are and say so in the log; the trial itself continues.
            self.failed = f"{type(exc).__name__}: {exc}"
            log.warning("trial %s: trust filter stopped at window %d: %s", ctx.trial_id, k, exc)
            return
        for o in outcomes:
            ctx.record_window(
                robot=o.result.robot,
                window=k,
                t_start=t_start,
                t_end=t_end,
                posterior=[float(x) for x in o.result.posterior],
                level=o.result.trust_level,
                data=self._data(o),
            )
        if self.acts and not self._last:
            self._apply(ctx, {o.result.robot: o.decision for o in outcomes})

    def _data(self, o: WindowOutcome) -> dict[str, Any]:
        data = o.data()
        snap = self.loop.strategy.snapshot()
        data["strategy"] = self.config["strategy"]
        data["trials_in_condition"] = snap["trials"]
        data["carry"] = snap["detector"][o.result.robot]
        if self._last and isinstance(self.loop.filter, LiveDynamics):
            data["dynamics_state"] = self.loop.filter.state()[o.result.robot]
        return data

    @staticmethod
    def _apply(ctx: TrialContext, decisions: dict[str, Any]) -> None:
        game = ctx.game
        autonomy, repair = game.autonomy, game.repair
        for robot, d in decisions.items():
            if abs(autonomy.get(robot, -1.0) - d.autonomy) > 1e-12:
                ctx.set_autonomy(robot, d.autonomy)
            if frozenset(repair.get(robot, frozenset())) != d.repair:
                ctx.set_repair(robot, sorted(d.repair))


def study_controllers() -> ControllerRegistry:
    """The controllers a study's server builds and recovers: the study's own and ``none``."""
    return ControllerRegistry({NAME: StudyController})


__all__ = [
    "NAME",
    "TRUST_SOURCES",
    "StudyController",
    "build_loop",
    "controller_config",
    "level_source",
    "register_latent",
    "study_controllers",
]
