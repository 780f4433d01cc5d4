"""The SAR game engine (SPEC §1–§2): pure, deterministic, ticked.

`Game.step(inputs)` advances exactly one tick. Tick `k` is game time `k / tick_rate`; a step
first applies the given inputs at that time (so an input sees the state the participant saw),
then completes whatever falls due by then (arrivals, sub-tasks, gas, robots' replies), lets the
robots re-plan after discrete changes, and checks the outcome. Between those discrete moments
nothing is computed: positions are interpolated from where and when a movement started, and a
step with no input and nothing due costs one comparison. The step returns one `InputResult`
per input: applied, or rejected with the reason.

Randomness: the obey/refuse draws come from one generator derived from the game seed; one draw
per conflicting instruction, in input order. No clock, no I/O, no global state.

The parts: `state` (the values), `rules` (what the human may do), `subtasks` (movement and
sub-tasks), `planner` (robot reasoning), `dialogue` (commands and replies, worded by `texts`),
`views` and `view_cache` (what the human sees). `Game` joins them and runs the tick.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

from app.game import rules
from app.game.dialogue import Dialogue
from app.game.inputs import (
    CONTROL_INPUTS,
    HUMAN_INPUTS,
    Abandon,
    Input,
    Inquire,
    Instruct,
    Move,
    Present,
    SetAutonomy,
    SetRepair,
    Treat,
    repair_strategies,
)
from app.game.planner import Planner
from app.game.scenario import Scenario
from app.game.settings import GameSettings
from app.game.state import GameState, check_level
from app.game.subtasks import Subtasks
from app.game.texts import REPORT_CONFIDENCE
from app.game.types import (
    ABANDONED,
    COMPLETED,
    EXPLOSION,
    SEARCH,
    SEEK,
    SHUT,
    TIME_LIMIT,
    TREAT,
    GameEvent,
    InputResult,
    Message,
    Outcome,
    StepResult,
)
from app.game.view_cache import ViewCache
from app.game.views import Views
from app.trust.events import HUMAN, RelationalEvent

_INPUT_TYPES = (*HUMAN_INPUTS, *CONTROL_INPUTS)
_SUBTASK_OF = {"search": SEARCH, "treat": TREAT, "shut_gas": SHUT}


class Game(GameState):
    """One trial. `autonomy` maps each robot to its level in [0, 1] (alpha = 1 - level)."""

    def __init__(
        self,
        scenario: Scenario,
        settings: GameSettings,
        autonomy: Mapping[str, float],
        seed: int | None = None,
    ) -> None:
        super().__init__(scenario, settings, autonomy, seed)
        #: movement and sub-tasks; a robot ready for its next step goes to the planner
        self.subtasks = Subtasks(self, lambda a, k: self.planner.robot_act(a, k))
        #: the robots' reasoning
        self.planner = Planner(self, self.subtasks)
        #: what the readers may see, built from scratch (`views`) and kept up to date
        self.views = Views(self)
        #: the human's commands and the robots' replies (an obeyed instruction goes to the planner)
        self.dialogue = Dialogue(self, self.planner)
        self._view_cache = ViewCache(self, self.views)
        self._pending_controls: list[GameEvent] = []
        self._next_due: float = 0  # tick 1 plans the robots
        self._started = False
        #: the in-game attention question: its ticks, the next one, the open one's deadline
        self._presence_ticks = sorted(settings.ticks(t) for t in settings.presence_checks)
        self._presence_next = 0
        self._presence_until = math.inf

    # -- views ---------------------------------------------------------------------------
    def human_view(self) -> dict:
        """What the participant may see (schema: docs/engine.md "Human view").

        A fresh dict each call; the entries inside (buildings, messages, positions, ...) are
        shared with other views and kept while their value does not change, so treat the view
        as read-only.
        """
        return self._view_cache.human_view()

    def human_view_patch(self, since: int | None) -> tuple[int, dict, dict]:
        """``(version, view, patch)``: the view now and its keys changed since version `since`
        (`ViewCache.human_view_patch`)."""
        return self._view_cache.human_view_patch(since)

    def full_state(self) -> dict:
        """Everything, for the experimenter: the human view plus what only robots know."""
        return self.views.full_state(self.human_view())

    # -- controls --------------------------------------------------------------------------
    def set_autonomy(self, robot: str, level: float) -> None:
        """Change a robot's autonomy from the next tick on (logged as a game event then)."""
        self._control(SetAutonomy(robot, float(level)))

    def set_repair(self, robot: str, strategies: Iterable[str]) -> None:
        """Deploy these repair strategies (SPEC §4) from the next tick on; empty for none."""
        self._control(SetRepair(robot, repair_strategies(strategies)))

    def _control(self, control: SetAutonomy | SetRepair) -> None:
        if control.robot not in self.robots:
            raise ValueError(f"unknown robot {control.robot!r}; robots are {self.robots}")
        if isinstance(control, SetAutonomy):
            check_level(control.level)
        # applied now (nothing happens between ticks), logged as an input of the next tick
        tick = self.tick + 1
        self.input_log.append((tick, control))
        self._pending_controls.extend(self._apply_control(control, tick))

    def _apply_control(self, control: SetAutonomy | SetRepair, tick: int) -> list[GameEvent]:
        agent = self.agents[control.robot]
        if isinstance(control, SetAutonomy):
            agent.autonomy = control.level
            return [
                GameEvent(
                    tick, tick / self.tick_rate, "autonomy", control.robot, {"level": control.level}
                )
            ]
        shown = self.gas_shown()
        agent.repair = control.strategies
        if SEEK not in agent.repair:
            agent.seek_pending.clear()
        data = {"strategies": sorted(control.strategies)}
        events = [GameEvent(tick, tick / self.tick_rate, "repair_strategies", control.robot, data)]
        if self.gas_shown() != shown:
            # show_critical_states starts (or stops) showing the hidden gas on the human's map:
            # a game event, so the information a repair gives is told apart from the autonomy
            events.append(
                GameEvent(
                    tick,
                    tick / self.tick_rate,
                    "gas_revealed",
                    control.robot,
                    {
                        "strategy": "show_critical_states",
                        "shown": not shown,
                        "building": self.gas_building,
                        "density": round(self.density(tick), 4),
                    },
                )
            )
        return events

    def inputs_by_tick(self) -> dict[int, list[Input]]:
        """Every input with the tick it applied at (controls included), for `replay`."""
        out: dict[int, list[Input]] = {}
        for tick, inp in self.input_log:
            out.setdefault(tick, []).append(inp)
        return out

    # -- the tick --------------------------------------------------------------------------
    def step(self, inputs: Sequence[Input] = ()) -> StepResult:
        """Advance one tick, applying `inputs` at its start."""
        if self.outcome is not None:
            k = self.tick
            over = rules.TRIAL_OVER
            events = [
                self.event(k, "rejected", HUMAN, {"input": i.to_dict(), "reason": over})
                for i in inputs
            ]
            self.game_log.extend(events)
            answers = [InputResult(i, over) for i in inputs]
            return StepResult(k, k / self.tick_rate, [], events, [], self.outcome, answers)
        self.tick = k = self.tick + 1
        if not inputs and k < self._next_due and not self._pending_controls:
            return StepResult(k, k / self.tick_rate, [], [], [], None)
        rel: list[RelationalEvent] = []
        gev: list[GameEvent] = []
        msgs: list[Message] = []
        self.step_relational, self.step_events, self.step_messages = rel, gev, msgs
        if self._pending_controls:
            gev.extend(self._pending_controls)
            self._pending_controls = []
        results: list[InputResult] = []
        for inp in inputs:
            self.input_log.append((k, inp))
            reason = self._apply(inp, k)
            if reason is not None:
                self._reject(k, inp, reason)
            results.append(InputResult(inp, reason))
        if self.outcome is None:  # an abandon ends the game at this tick
            self._advance(k)
        self.relational_log.extend(rel)
        self.message_log.extend(msgs)
        self.game_log.extend(gev)
        return StepResult(k, k / self.tick_rate, rel, gev, msgs, self.outcome, results)

    def _advance(self, k: int) -> None:
        if not self._started:
            self._started = True
            self.world_changed = True
        self._presence_tick(k)
        for agent in self.agents.values():
            if agent.due <= k:
                self.subtasks.complete(agent, k)
        if self.leak_open:
            if k >= self.explosion_tick:
                self.step_events.append(
                    self.event(k, "explosion", None, {"building": self.gas_building})
                )
                self._finish(k, False, EXPLOSION)
                return
            if not self.alarm and k >= self.density_tick:
                self.planner.raise_alarm(k, "density")
        if self.world_changed or self.replan:
            self.planner.plan_robots(k)
        elif self.leak_open and not self.alarm and k >= self.alarm_check:
            self.planner.check_alarm(k)
            if self.world_changed:
                self.planner.plan_robots(k)
        replies = self.replies
        while replies and replies[0][0] <= k:
            _, robot, reply = replies.popleft()
            self.dialogue.deliver(k, robot, reply)
        if self.outcome is None:
            if (
                self.n_searched == self.n_buildings
                and self.n_delivered == self.n_injured
                and not self.leak_open
            ):
                self._finish(k, True, COMPLETED)
            elif k >= self.limit_tick:
                self._finish(k, False, TIME_LIMIT)
        self._schedule()

    def _presence_tick(self, k: int) -> None:
        """The attention question: missed when its time is up; a new one when it is due."""
        if self.presence is not None and k >= self._presence_until:
            self.step_events.append(
                self.event(k, "presence_missed", HUMAN, {"index": self.presence["index"]})
            )
            self.presence, self._presence_until = None, math.inf
        ticks = self._presence_ticks
        if self._presence_next < len(ticks) and k >= ticks[self._presence_next]:
            if self.presence is not None:  # the next one is due before this was answered
                self.step_events.append(
                    self.event(k, "presence_missed", HUMAN, {"index": self.presence["index"]})
                )
            self._presence_next += 1
            until = k + self.settings.ticks(self.settings.presence_window)
            self.presence = {"index": self._presence_next, "since": k / self.tick_rate,
                             "until": until / self.tick_rate}  # fmt: skip
            self._presence_until = until
            self.step_events.append(self.event(k, "presence_prompt", HUMAN, dict(self.presence)))

    def _present(self, k: int) -> str | None:
        """The participant answered the attention question (None), or there is none open."""
        if self.presence is None:
            return "There is no question to answer."
        latency = round(k / self.tick_rate - self.presence["since"], 4)
        self.step_events.append(
            self.event(k, "presence_answer", HUMAN,
                        {"index": self.presence["index"], "latency": latency})
        )  # fmt: skip
        self.presence, self._presence_until = None, math.inf
        return None

    def _schedule(self) -> None:
        due = min(a.due for a in self.agents.values())
        if self._presence_next < len(self._presence_ticks):
            due = min(due, self._presence_ticks[self._presence_next])
        due = min(due, self._presence_until)
        if self.replies:
            due = min(due, self.replies[0][0])
        if self.leak_open:
            due = min(due, self.explosion_tick)
            if not self.alarm:
                due = min(due, self.density_tick, self.alarm_check)
        due = min(due, self.limit_tick)
        self._next_due = due

    def _finish(self, k: int, success: bool, reason: str) -> None:
        self.outcome = Outcome(success, reason, k, k / self.tick_rate)
        self.step_events.append(self.event(k, "outcome", None, self.outcome.to_dict()))
        self._next_due = math.inf
        if not success:
            for a in self.robot_agents:
                if a.refusals:
                    self.planner.mistake(a, k, None)

    def _reject(self, k: int, inp: Input, reason: str) -> None:
        self.last_rejected = {"time": k / self.tick_rate, "input": inp.to_dict(), "reason": reason}
        self.step_events.append(
            self.event(k, "rejected", HUMAN, {"input": inp.to_dict(), "reason": reason})
        )

    # -- inputs ----------------------------------------------------------------------------
    def _apply(self, inp: Input, k: int) -> str | None:
        """Apply one input at tick `k`; returns why it cannot apply (None: applied)."""
        if not isinstance(inp, _INPUT_TYPES):
            raise TypeError(
                f"not a game input: {inp!r} (build inputs with app.game.inputs.parse_input)"
            )
        if isinstance(inp, Present):
            return self._present(k)
        if isinstance(inp, Abandon):
            if self.outcome is None:
                self._finish(k, False, ABANDONED)
            return None
        if isinstance(inp, SetAutonomy | SetRepair):
            if inp.robot not in self.robots:
                return f"There is no robot {inp.robot}."
            if isinstance(inp, SetAutonomy) and not 0.0 <= inp.level <= 1.0:
                return f"Autonomy must be in [0, 1], got {inp.level}."
            self.step_events.extend(self._apply_control(inp, k))
            return None
        if isinstance(inp, Inquire | Instruct):
            return self.dialogue.command(inp, k)
        h = self.human
        if isinstance(inp, Move):
            reason = rules.move_reason(self, inp.target)
            if reason is None:
                self.subtasks.start_move(h, k, inp.target, self.settings.human_speed)
            return reason
        reason = rules.subtask_reason(self, inp.kind)
        if reason is not None:
            return reason
        b = h.location
        assert isinstance(b, int)
        victim = rules.waiting_victim(self, b) if isinstance(inp, Treat) else None
        self.subtasks.start_work(h, k, _SUBTASK_OF[inp.kind], b, victim)
        return None


def replay(
    seed: int,
    settings: GameSettings,
    autonomy: Mapping[str, float],
    inputs_by_tick: Mapping[int, Sequence[Input]],
    *,
    scenario: Scenario | None = None,
    until_tick: int | None = None,
) -> tuple[Game, list[StepResult]]:
    """Re-run a trial from its seed and logged inputs (controls included): event for event.

    Steps to `until_tick` (default: to the outcome; every trial ends by the time limit).
    Returns the game and the results of every step.
    """
    from app.game.scenario import generate_scenario

    game = Game(scenario or generate_scenario(seed, settings), settings, autonomy, seed)
    results = []
    while game.outcome is None and (until_tick is None or game.tick < until_tick):
        results.append(game.step(inputs_by_tick.get(game.tick + 1, ())))
    return game, results


__all__ = [
    "REPORT_CONFIDENCE",
    "Game",
    "GameEvent",
    "InputResult",
    "Message",
    "Outcome",
    "StepResult",
    "replay",
]
