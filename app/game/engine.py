"""The SAR game engine (SPEC §1–§2): pure, deterministic, ticked.

`Game.step(inputs)` advances exactly one tick. Tick `k` is game time `k / tick_rate`; a step
first applies the given inputs at that time (so an input sees the state the participant saw),
then completes whatever falls due by then (arrivals, sub-tasks, gas, robots' replies), lets the
robots re-plan after discrete changes, and checks the outcome. Between those discrete moments
nothing is computed: positions are interpolated from where and when a movement started, and a
step with no input and nothing due costs one comparison.

Randomness: the obey/refuse draws come from one generator derived from the game seed; one draw
per conflicting instruction, in input order. No clock, no I/O, no global state.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from app.game.inputs import (
    CONTROL_INPUTS,
    HUMAN_INPUTS,
    REPAIR_STRATEGIES,
    Carry,
    Extinguish,
    Input,
    Inquire,
    Instruct,
    Move,
    Search,
    SetAutonomy,
    SetRepair,
    ShutGas,
    Treat,
)
from app.game.scenario import SHELTER, Scenario, child_rng
from app.game.settings import GameSettings
from app.trust.events import (
    COMPLY,
    HUMAN,
    INQUIRE,
    INSTRUCT,
    REFUSE,
    REPAIR,
    REPORT,
    ROBOTS,
    RelationalEvent,
)

_INPUT_TYPES = (*HUMAN_INPUTS, *CONTROL_INPUTS)
_OBEY_STREAM = 10  # spawn key of the obey/refuse stream of the game seed

# robot task kinds
SHUT = "shut_gas"
CARRY = "carry"
EXTINGUISH = "extinguish"
SEARCH = "search"
WAIT = "wait"
INSTRUCTED = "instructed"
TREAT = "treat"
SEEK = "seek_confirmation"

# agent activities
IDLE = "idle"
MOVING = "moving"
CARRYING = "carrying"

#: confidence a robot attaches to a report under `convey_uncertainty`, by the task it reports
REPORT_CONFIDENCE: dict[str, float] = {
    SHUT: 0.95,
    CARRY: 0.9,
    EXTINGUISH: 0.85,
    SEARCH: 0.75,
    WAIT: 0.7,
    INSTRUCTED: 0.6,
}

#: victim states; the human view shows `carried` as `treated` (it cannot see what robots do)
UNINJURED, INJURED, TREATED, CARRIED, DELIVERED = (
    "uninjured",
    "injured",
    "treated",
    "carried",
    "delivered",
)


@dataclass(frozen=True, slots=True)
class GameEvent:
    """An action or state change: not a message, not a relational event."""

    tick: int
    time: float
    kind: str
    actor: str | None
    data: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "tick": self.tick,
            "time": self.time,
            "kind": self.kind,
            "actor": self.actor,
            "data": self.data,
        }


@dataclass(frozen=True, slots=True)
class Message:
    """A relational event with the text the UI shows; `strategy` names the repair, if any."""

    event: RelationalEvent
    text: str
    strategy: str | None = None
    data: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict:
        e = self.event
        return {
            "time": e.time,
            "sender": e.sender,
            "receiver": e.receiver,
            "type": e.type,
            "weight": e.weight,
            "text": self.text,
            "strategy": self.strategy,
            "data": self.data,
        }


@dataclass(frozen=True, slots=True)
class Outcome:
    success: bool
    reason: str  # "completed", "explosion" or "time_limit"
    tick: int
    time: float

    @property
    def result(self) -> str:
        return "success" if self.success else "failure"

    def to_dict(self) -> dict:
        return {"result": self.result, "reason": self.reason, "tick": self.tick, "time": self.time}


@dataclass(slots=True)
class StepResult:
    tick: int
    time: float
    relational_events: list[RelationalEvent]
    game_events: list[GameEvent]
    messages: list[Message]
    outcome: Outcome | None


class _Agent:
    __slots__ = (
        "activity",
        "autonomy",
        "dest",
        "dist",
        "due",
        "held",
        "location",
        "name",
        "refusals",
        "refused_for",
        "repair",
        "seek_pending",
        "speed",
        "start",
        "t0",
        "task",
        "task_building",
        "ux",
        "uy",
        "victim",
        "work",
        "work_building",
        "work_start",
        "x",
        "y",
    )

    def __init__(self, name: str, x: float, y: float, speed: float) -> None:
        self.name = name
        self.x, self.y = x, y  # position at tick t0 (or now, when not moving)
        self.speed = speed  # speed of the current movement
        self.t0 = 0
        self.ux = self.uy = 0.0
        self.dist = 0.0
        self.dest: int | str | None = None  # movement target
        self.location: int | str | None = SHELTER  # where the agent stands (None: in transit)
        self.activity = IDLE  # idle, moving, carrying, or a sub-task kind
        self.due = math.inf  # tick of the next arrival / sub-task end
        self.work: str | None = None
        self.work_building: int | None = None
        self.work_start = 0
        self.victim: int | None = None
        # robots only
        self.task: str | None = None  # the planned task kind (None: not planned yet)
        self.task_building: int | str | None = None
        self.held: int | None = None  # building of an obeyed instruction
        self.autonomy = 0.5
        self.repair: frozenset[str] = frozenset()
        self.refused_for: int | None = None
        self.refusals = 0
        self.seek_pending: dict[int, int] = {}  # building -> last tick a resend is obeyed
        self.start = (x, y)


def _place(building: int | str | None) -> str:
    if building == SHELTER:
        return "the shelter"
    return f"Building {building}"


class Game:
    """One trial. `autonomy` maps each robot to its level in [0, 1] (alpha = 1 - level)."""

    def __init__(
        self,
        scenario: Scenario,
        settings: GameSettings,
        autonomy: Mapping[str, float],
        seed: int | None = None,
    ) -> None:
        self.scenario = scenario
        self.settings = settings
        self.seed = scenario.seed if seed is None else int(seed)
        self.robots: tuple[str, ...] = ROBOTS
        for robot in self.robots:
            if robot not in autonomy:
                raise ValueError(f"autonomy is missing robot {robot!r}")
        for robot, level in autonomy.items():
            if robot not in self.robots:
                raise ValueError(f"unknown robot {robot!r} in autonomy; robots are {ROBOTS}")
            _check_level(level)
        s = settings
        self._rate = s.tick_rate
        self._dt = 1.0 / s.tick_rate
        self._rng = child_rng(self.seed, _OBEY_STREAM)
        self.tick = 0
        n = len(scenario.buildings)
        self.n_buildings = n
        self._xy: dict[int | str, tuple[float, float]] = {SHELTER: scenario.shelter}
        for b in scenario.buildings:
            self._xy[b.id] = (b.x, b.y)
        self.fire = [False] + [b.fire for b in scenario.buildings]
        self.searched = [False] * (n + 1)
        self.victims_at: list[list[int]] = [[]] + [list(b.victims) for b in scenario.buildings]
        self.victim_injured = {v.id: v.injured for v in scenario.victims}
        self.victim_building = {v.id: v.building for v in scenario.victims}
        self.victim_state: dict[int, str | None] = {v.id: None for v in scenario.victims}
        self.n_injured = sum(v.injured for v in scenario.victims)
        self.n_delivered = 0
        self.n_searched = 0
        self.gas_building = scenario.gas_building
        self.leak_open = True
        self.shut_tick: int | None = None
        self.alarm = False
        self.gas_robot: str | None = None
        self.gas_known: dict[str, Any] | None = None  # what the human learned of the gas
        self._explosion_tick = math.ceil(scenario.explosion_time * self._rate - 1e-9)
        self._density_tick = math.ceil(
            s.gas_replan_density * scenario.explosion_time * self._rate - 1e-9
        )
        self._alarm_check = 0  # tick of the next time-based priority-(1) check
        self._limit_tick = s.time_limit_ticks
        self._reply_ticks = round(s.reply_delay * self._rate)
        self._resend_ticks = round(s.resend_window * self._rate)
        self._durations = {
            EXTINGUISH: s.ticks(s.extinguish_duration),
            SEARCH: s.ticks(s.search_duration),
            TREAT: s.ticks(s.treat_duration),
            SHUT: s.ticks(s.shut_gas_duration),
        }
        # who is doing which exclusive sub-task where: (kind, building) -> actor
        self._busy: dict[tuple[str, int], str] = {}
        self._treating: set[int] = set()  # victims being treated

        sx, sy = scenario.shelter
        self.human = _Agent(HUMAN, sx, sy, s.human_speed)
        self.agents: dict[str, _Agent] = {HUMAN: self.human}
        for robot in self.robots:
            agent = _Agent(robot, sx, sy, s.robot_speed)
            agent.autonomy = float(autonomy[robot])
            self.agents[robot] = agent
        self._robot_agents = [self.agents[r] for r in self.robots]
        self._view_agents = [self.human, *self._robot_agents]

        self._replies: deque[tuple[int, str, Any]] = deque()  # (due tick, robot, reply)
        self.outcome: Outcome | None = None
        self.relational_log: list[RelationalEvent] = []
        self.message_log: list[Message] = []
        self._message_views: list[dict] = []  # message_log as dicts, for the views
        self._world_version = 0  # bumped at every completion: the buildings view is stale
        self._buildings_version = -1
        self._buildings_view: list[dict] = []
        # the human view, kept up to date incrementally (_refresh_view)
        self._view: dict | None = None
        self._view_version = 0
        self._view_changed: dict[str, int] = {}  # key -> version at which its value changed
        self._view_last_changes: dict[str, Any] = {}  # the keys changed at _view_version
        self._view_stamps: dict[str, Any] = {}  # key -> what its value was computed from
        self._position_entries: dict[str, tuple[float, float, dict]] = {}  # standing agents
        self.game_log: list[GameEvent] = []
        self.input_log: list[tuple[int, Input]] = []
        self._pending_controls: list[GameEvent] = []
        self.last_rejected: dict[str, Any] | None = None
        # per-step buffers
        self._rel: list[RelationalEvent] = []
        self._gev: list[GameEvent] = []
        self._msgs: list[Message] = []
        self._changed = False
        self._replan: set[str] = set()
        self._next_due = 0  # tick 1 plans the robots
        self._started = False

    # -- public ----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.tick / self._rate

    @property
    def autonomy(self) -> dict[str, float]:
        return {r: self.agents[r].autonomy for r in self.robots}

    @property
    def repair(self) -> dict[str, frozenset[str]]:
        return {r: self.agents[r].repair for r in self.robots}

    def density(self, tick: int | None = None) -> float:
        """Gas density at `tick` (default now): rises linearly, frozen once the leak is shut."""
        k = self.tick if tick is None else tick
        if self.shut_tick is not None:
            k = min(k, self.shut_tick)
        return min(1.0, k / self._rate / self.scenario.explosion_time)

    def set_autonomy(self, robot: str, level: float) -> None:
        """Change a robot's autonomy from the next tick on (logged as a game event then)."""
        self._control(SetAutonomy(robot, float(level)))

    def set_repair(self, robot: str, strategies: Iterable[str]) -> None:
        """Deploy these repair strategies (SPEC §4) from the next tick on; empty for none."""
        self._control(SetRepair(robot, frozenset(strategies)))

    def _control(self, control: SetAutonomy | SetRepair) -> None:
        if control.robot not in self.robots:
            raise ValueError(f"unknown robot {control.robot!r}; robots are {self.robots}")
        if isinstance(control, SetAutonomy):
            _check_level(control.level)
        else:
            unknown = set(control.strategies) - set(REPAIR_STRATEGIES)
            if unknown:
                raise ValueError(f"unknown repair strategies {sorted(unknown)}")
        # applied now (nothing happens between ticks), logged as an input of the next tick
        tick = self.tick + 1
        self.input_log.append((tick, control))
        self._pending_controls.append(self._apply_control(control, tick))

    def _apply_control(self, control: SetAutonomy | SetRepair, tick: int) -> GameEvent:
        agent = self.agents[control.robot]
        if isinstance(control, SetAutonomy):
            agent.autonomy = control.level
            return GameEvent(
                tick, tick / self._rate, "autonomy", control.robot, {"level": control.level}
            )
        agent.repair = control.strategies
        if SEEK not in agent.repair:
            agent.seek_pending.clear()
        data = {"strategies": sorted(control.strategies)}
        return GameEvent(tick, tick / self._rate, "repair_strategies", control.robot, data)

    def inputs_by_tick(self) -> dict[int, list[Input]]:
        """Every input with the tick it applied at (controls included), for `replay`."""
        out: dict[int, list[Input]] = {}
        for tick, inp in self.input_log:
            out.setdefault(tick, []).append(inp)
        return out

    def step(self, inputs: Sequence[Input] = ()) -> StepResult:
        """Advance one tick, applying `inputs` at its start."""
        if self.outcome is not None:
            k = self.tick
            over = "The trial is over."
            events = [
                self._event(k, "rejected", HUMAN, {"input": i.to_dict(), "reason": over})
                for i in inputs
            ]
            self.game_log.extend(events)
            return StepResult(k, k / self._rate, [], events, [], self.outcome)
        self.tick = k = self.tick + 1
        if not inputs and k < self._next_due and not self._pending_controls:
            return StepResult(k, k / self._rate, [], [], [], None)
        self._rel = rel = []
        self._gev = gev = []
        self._msgs = msgs = []
        if self._pending_controls:
            gev.extend(self._pending_controls)
            self._pending_controls = []
        for inp in inputs:
            self.input_log.append((k, inp))
            self._apply(inp, k)
        self._advance(k)
        self.relational_log.extend(rel)
        self.message_log.extend(msgs)
        self.game_log.extend(gev)
        return StepResult(k, k / self._rate, rel, gev, msgs, self.outcome)

    # -- the tick --------------------------------------------------------------------------
    def _advance(self, k: int) -> None:
        if not self._started:
            self._started = True
            self._changed = True
        for agent in self.agents.values():
            if agent.due <= k:
                self._complete(agent, k)
        if self.leak_open:
            if k >= self._explosion_tick:
                self._gev.append(self._event(k, "explosion", None, {"building": self.gas_building}))
                self._finish(k, False, "explosion")
                return
            if not self.alarm and k >= self._density_tick:
                self._raise_alarm(k, "density")
        if self._changed or self._replan:
            self._plan_robots(k)
        elif self.leak_open and not self.alarm and k >= self._alarm_check:
            self._check_alarm(k)
            if self._changed:
                self._plan_robots(k)
        replies = self._replies
        while replies and replies[0][0] <= k:
            _, robot, reply = replies.popleft()
            self._deliver(k, robot, reply)
        if self.outcome is None:
            if (
                self.n_searched == self.n_buildings
                and self.n_delivered == self.n_injured
                and not self.leak_open
            ):
                self._finish(k, True, "completed")
            elif k >= self._limit_tick:
                self._finish(k, False, "time_limit")
        self._schedule()

    def _schedule(self) -> None:
        due = min(a.due for a in self.agents.values())
        if self._replies:
            due = min(due, self._replies[0][0])
        if self.leak_open:
            due = min(due, self._explosion_tick)
            if not self.alarm:
                due = min(due, self._density_tick, self._alarm_check)
        due = min(due, self._limit_tick)
        self._next_due = due

    def _finish(self, k: int, success: bool, reason: str) -> None:
        self.outcome = Outcome(success, reason, k, k / self._rate)
        self._gev.append(self._event(k, "outcome", None, self.outcome.to_dict()))
        self._next_due = math.inf
        if not success:
            for a in self._robot_agents:
                if a.refusals:
                    self._mistake(a, k, None)

    def _event(self, k: int, kind: str, actor: str | None, data: dict | None = None) -> GameEvent:
        return GameEvent(k, k / self._rate, kind, actor, data or {})

    def _reject(self, k: int, inp: Input, reason: str) -> None:
        self.last_rejected = {"time": k / self._rate, "input": inp.to_dict(), "reason": reason}
        self._gev.append(
            self._event(k, "rejected", HUMAN, {"input": inp.to_dict(), "reason": reason})
        )

    # -- geometry --------------------------------------------------------------------------
    def position(self, name: str, tick: int | None = None) -> tuple[float, float]:
        """Where agent `name` is at `tick` (default now)."""
        a = self.agents[name]
        k = self.tick if tick is None else tick
        if a.activity in (MOVING, CARRYING):
            s = min(a.speed * (k - a.t0) / self._rate, a.dist)
            return (a.x + a.ux * s, a.y + a.uy * s)
        return (a.x, a.y)

    def _dist(self, xy: tuple[float, float], target: int | str) -> float:
        tx, ty = self._xy[target]
        return math.hypot(tx - xy[0], ty - xy[1])

    def _start_move(
        self, a: _Agent, k: int, dest: int | str, speed: float, carrying: bool = False
    ) -> None:
        x, y = self.position(a.name, k)
        tx, ty = self._xy[dest]
        dist = math.hypot(tx - x, ty - y)
        a.x, a.y, a.t0, a.speed, a.dest, a.location = x, y, k, speed, dest, None
        a.dist = dist
        if dist > 0:
            a.ux, a.uy = (tx - x) / dist, (ty - y) / dist
        else:
            a.ux = a.uy = 0.0
        a.activity = CARRYING if carrying else MOVING
        a.due = k + math.ceil(dist / speed * self._rate - 1e-9)
        if not carrying:
            self._gev.append(
                self._event(k, "move", a.name, {"target": dest, "arrive_time": a.due / self._rate})
            )
        if a.due <= k:
            self._complete(a, k)

    # -- inputs ----------------------------------------------------------------------------
    def _apply(self, inp: Input, k: int) -> None:
        if not isinstance(inp, _INPUT_TYPES):
            raise TypeError(
                f"not a game input: {inp!r} (build inputs with app.game.inputs.parse_input)"
            )
        h = self.human
        if isinstance(inp, SetAutonomy | SetRepair):
            if inp.robot not in self.robots:
                self._reject(k, inp, f"There is no robot {inp.robot}.")
            elif isinstance(inp, SetAutonomy) and not 0.0 <= inp.level <= 1.0:
                self._reject(k, inp, f"Autonomy must be in [0, 1], got {inp.level}.")
            else:
                self._gev.append(self._apply_control(inp, k))
            return
        if isinstance(inp, Inquire | Instruct):
            self._command(inp, k)
            return
        busy = h.activity not in (IDLE, MOVING)
        if isinstance(inp, Move):
            target = inp.target
            if target != SHELTER and not (
                isinstance(target, int) and 1 <= target <= self.n_buildings
            ):
                self._reject(k, inp, f"There is no building {target}.")
            elif busy:
                self._reject(k, inp, f"You are busy ({h.activity.replace('_', ' ')}).")
            elif h.location == target:
                self._reject(k, inp, f"You are already at {_place(target)}.")
            else:
                self._start_move(h, k, target, self.settings.human_speed)
            return
        if isinstance(inp, Extinguish):
            self._reject(k, inp, "Only robots can put out fires.")
            return
        if isinstance(inp, Carry):
            self._reject(k, inp, "Only robots can carry victims to the shelter.")
            return
        if busy:
            self._reject(k, inp, f"You are busy ({h.activity.replace('_', ' ')}).")
            return
        b = h.location
        if not isinstance(b, int):
            where = "on the way" if h.activity == MOVING else "at the shelter"
            self._reject(k, inp, f"You must be at a building to do that (you are {where}).")
            return
        if self.fire[b]:
            self._reject(k, inp, f"The entrance of Building {b} is blocked by fire.")
            return
        if isinstance(inp, Search):
            if self.searched[b]:
                self._reject(k, inp, f"Building {b} has already been searched.")
            elif (SEARCH, b) in self._busy:
                self._reject(k, inp, f"Building {b} is already being searched.")
            else:
                self._start_work(h, k, SEARCH, b)
        elif isinstance(inp, Treat):
            if not self.searched[b]:
                self._reject(k, inp, f"Building {b} has not been searched yet.")
                return
            waiting = [
                v
                for v in self.victims_at[b]
                if self.victim_state[v] == INJURED and v not in self._treating
            ]
            victim = waiting[0] if waiting else None
            if victim is None:
                self._reject(k, inp, f"There is no injured victim to treat in Building {b}.")
            else:
                self._start_work(h, k, TREAT, b, victim)
        elif isinstance(inp, ShutGas):
            if b != self.gas_building:
                self._reject(k, inp, f"There is no gas leak in Building {b}.")
            elif not self.leak_open:
                self._reject(k, inp, "The gas leak is already shut down.")
            elif (SHUT, b) in self._busy:
                self._reject(k, inp, "The gas leak is already being shut down.")
            else:
                self._start_work(h, k, SHUT, b)

    def _command(self, inp: Inquire | Instruct, k: int) -> None:
        robot = inp.robot
        if robot not in self.robots:
            self._reject(k, inp, f"There is no robot {robot}.")
            return
        t = k / self._rate
        if isinstance(inp, Inquire):
            event = RelationalEvent(t, HUMAN, robot, INQUIRE)
            self._emit(event, "Status?", None, {})
            self._replies.append((k + self._reply_ticks, robot, ("report",)))
            return
        b = inp.building
        if not 1 <= b <= self.n_buildings:
            self._reject(k, inp, f"There is no building {b}.")
            return
        self._emit(
            RelationalEvent(t, HUMAN, robot, INSTRUCT),
            f"Go to Building {b}.",
            None,
            {"building": b},
        )
        a = self.agents[robot]
        target = a.held if a.held is not None else a.task_building
        idle = a.held is None and a.task in (None, WAIT)
        data: dict[str, Any] = {"building": b, "robot_target": target}
        if target == b and not idle:
            decision = "comply"  # it is going there anyway; its own plan goes on
        elif idle:
            decision = "comply"  # nothing else to do: it goes, as if it had obeyed
        elif SEEK in a.repair and a.seek_pending.get(b, -1) >= k:
            decision = "obey_resend"
            del a.seek_pending[b]
        else:
            alpha = 1.0 - a.autonomy
            u = float(self._rng.random())
            data.update(alpha=alpha, draw=u)
            decision = "obey" if u < alpha else "refuse"
        data["decision"] = decision
        self._gev.append(self._event(k, "instruction", robot, data))
        if decision == "comply" and not idle:
            reply = (COMPLY, "Sure, I am going there.", None, {})
        elif decision == "refuse":
            a.refusals += 1
            a.refused_for = target if isinstance(target, int) else None
            reply = self._refusal(a, k, b, target)
        else:
            reply = (COMPLY, "Sure, I am going there.", None, {})
            self._obey(a, k, b)
        self._replies.append((k + self._reply_ticks, robot, reply))

    def _refusal(self, a: _Agent, k: int, b: int, target: int | str | None) -> tuple:
        if SEEK in a.repair:
            a.seek_pending[b] = k + self._resend_ticks
            gas = self.gas_building
            pct = round(100 * self.density(k))
            text = (
                "Instruction received. However, I have the following additional environmental "
                "information that may be useful for you to refine the decisions: gas density at "
                f"Building {gas} is {pct}%. Please resend your decision."
            )
            return (REPAIR, text, SEEK, {"gas_building": gas, "density": pct / 100})
        if "explanation" in a.repair:
            where = self.gas_building if a.task == SHUT else target
            text = (
                "My priority has been adjusted due to an observed dangerous condition in "
                f"{_place(where)}."
            )
            return (REPAIR, text, "explanation", {"building": where})
        return (REFUSE, f"Sorry, but I have to prioritize going to {_place(target)}.", None, {})

    def _emit(self, event: RelationalEvent, text: str, strategy: str | None, data: dict) -> None:
        message = Message(event, text, strategy, data)
        self._rel.append(event)
        self._msgs.append(message)
        self._message_views.append(message.to_dict())

    def _deliver(self, k: int, robot: str, reply: tuple) -> None:
        t = k / self._rate
        if reply[0] == "report":
            kind, text, strategy, data = self._report(self.agents[robot], k)
        else:
            kind, text, strategy, data = reply
        self._emit(RelationalEvent(t, robot, HUMAN, kind), text, strategy, data)
        gas = data.get("gas_building")
        if gas is not None:
            self._learn_gas(k, "message", data.get("density"))

    def _report(self, a: _Agent, k: int) -> tuple:
        data: dict[str, Any] = {}
        task = INSTRUCTED if a.held is not None else a.task
        b = a.held if a.held is not None else a.task_building
        if a.activity == CARRYING:
            text, task = "I'm escorting the injured victim to the shelter.", CARRY
        elif a.activity == EXTINGUISH:
            text = f"I'm putting down the fire at Building {a.work_building}."
        elif a.activity == SEARCH:
            text = f"I'm searching Building {a.work_building}."
        elif a.activity == SHUT:
            text = f"I'm shutting down the gas leak in Building {a.work_building}."
            data["gas_building"] = a.work_building
        elif task == INSTRUCTED:
            text = f"I'm going to Building {b} as you instructed."
        elif task == SHUT:
            if self.fire[b]:
                text = f"I'm going to Building {b} to put down the fire and shut down the gas leak."
            else:
                text = f"I'm going to Building {b} to shut down the gas leak."
            data["gas_building"] = b
        elif task == CARRY:
            text = f"I'm going to Building {b} to carry an injured victim to the shelter."
        elif task == EXTINGUISH:
            text = f"I'm going to Building {b} to put down the fire."
        elif task == SEARCH:
            text = f"I'm going to search Building {b}."
        elif a.location == SHELTER:
            text = "I'm waiting at the shelter."
        else:
            text = "I'm going back to the shelter to wait."
        data["task"] = task
        if "convey_uncertainty" in a.repair:
            confidence = REPORT_CONFIDENCE.get(task or WAIT, 0.7)
            data["confidence"] = confidence
            return (
                REPAIR,
                f"{text} (Confidence: {round(100 * confidence)}%.)",
                "convey_uncertainty",
                data,
            )
        return (REPORT, text, None, data)

    def _learn_gas(self, k: int, source: str, density: float | None) -> None:
        known = self.gas_known
        if known is None or density is not None:
            first = known is None
            self.gas_known = {
                "building": self.gas_building,
                "density": density,
                "as_of": k / self._rate if density is not None else None,
                "source": source if first else known["source"],
            }
            if first:
                self._gev.append(self._event(k, "gas_learned", HUMAN, {"source": source}))

    # -- sub-tasks -------------------------------------------------------------------------
    def _start_work(self, a: _Agent, k: int, kind: str, b: int, victim: int | None = None) -> None:
        a.activity = a.work = kind
        a.work_building, a.victim, a.work_start = b, victim, k
        a.due = k + self._durations[kind]
        if victim is not None:
            self._treating.add(victim)
        else:
            self._busy[(kind, b)] = a.name
        data: dict[str, Any] = {
            "task": kind,
            "building": b,
            "duration": self._durations[kind] / self._rate,
        }
        if victim is not None:
            data["victim"] = victim
        self._gev.append(self._event(k, "subtask_start", a.name, data))

    def _complete(self, a: _Agent, k: int) -> None:
        """Whatever agent `a` had due now: an arrival, a delivery or a sub-task's end."""
        activity = a.activity
        a.due = math.inf
        self._world_version += 1
        if activity in (MOVING, CARRYING):
            a.x, a.y = self._xy[a.dest]
            a.location, a.activity = a.dest, IDLE
            if activity == CARRYING:
                v = a.victim
                a.victim = None
                self.victim_state[v] = DELIVERED
                self.n_delivered += 1
                self._gev.append(
                    self._event(k, "subtask_finish", a.name, {"task": CARRY, "victim": v})
                )
                self._gev.append(self._event(k, "victim_delivered", a.name, {"victim": v}))
                self._changed = True
                if a.held is not None:
                    self._robot_act(a, k)
                else:
                    self._replan.add(a.name)
                return
            self._gev.append(self._event(k, "arrive", a.name, {"location": a.location}))
            if a is not self.human:
                self._robot_act(a, k)
            return
        # a sub-task ends
        kind, b, v = a.work, a.work_building, a.victim
        a.activity, a.work, a.victim = IDLE, None, None
        data: dict[str, Any] = {"task": kind, "building": b}
        if v is not None:
            data["victim"] = v
        self._gev.append(self._event(k, "subtask_finish", a.name, data))
        self._changed = True
        if kind == EXTINGUISH:
            self.fire[b] = False
            self._gev.append(self._event(k, "fire_out", a.name, {"building": b}))
        elif kind == SEARCH:
            del self._busy[(SEARCH, b)]
            self.searched[b] = True
            self.n_searched += 1
            revealed = []
            for victim in self.victims_at[b]:
                injured = self.victim_injured[victim]
                self.victim_state[victim] = INJURED if injured else UNINJURED
                revealed.append({"id": victim, "injured": injured})
            self._gev.append(
                self._event(k, "victims_revealed", a.name, {"building": b, "victims": revealed})
            )
            if a is self.human and b == self.gas_building:
                self._learn_gas(k, "search", self.density(k))
        elif kind == TREAT:
            self._treating.discard(v)
            self.victim_state[v] = TREATED
            self._gev.append(self._event(k, "victim_treated", a.name, {"victim": v, "building": b}))
        elif kind == SHUT:
            del self._busy[(SHUT, b)]
            self.leak_open = False
            self.shut_tick = k
            self._gev.append(
                self._event(k, "gas_shut", a.name, {"building": b, "density": self.density(k)})
            )
        if a is not self.human:
            if a.held is not None:
                self._robot_act(a, k)
            else:
                self._replan.add(a.name)

    # -- robot reasoning -------------------------------------------------------------------
    def _can(self, a: _Agent, kind: str, b: int) -> bool:
        """Whether robot `a` could start `kind` at building `b` (ignoring where it is)."""
        if kind == EXTINGUISH:
            return self.fire[b] and (EXTINGUISH, b) not in self._busy
        if self.fire[b]:
            return False
        if kind == SEARCH:
            return not self.searched[b] and (SEARCH, b) not in self._busy
        if kind == SHUT:
            return b == self.gas_building and self.leak_open and (SHUT, b) not in self._busy
        if kind == CARRY:
            return any(self.victim_state[v] == TREATED for v in self.victims_at[b])
        return False

    def _robot_act(self, a: _Agent, k: int) -> None:
        """Robot `a` stands at its target: start the next thing it can do there, or re-plan."""
        b = a.location
        if a.held is not None:
            if b != a.held:
                self._start_move(a, k, a.held, self.settings.robot_speed)
                return
            for kind in (EXTINGUISH, SEARCH, SHUT, CARRY):
                if self._can(a, kind, b):
                    self._begin(a, k, kind, b)
                    return
            self._gev.append(self._event(k, "instruction_done", a.name, {"building": b}))
            a.held = None
            a.task = a.task_building = None
            self._replan.add(a.name)
            return
        if not isinstance(b, int) or b != a.task_building:
            if a.task == WAIT and b == SHELTER:
                return
            self._replan.add(a.name)
            return
        chain = (EXTINGUISH, SHUT) if a.task == SHUT else (a.task,)
        for kind in chain:
            if self._can(a, kind, b):
                a.refused_for = None
                self._begin(a, k, kind, b)
                return
        if a.refused_for == b:  # it refused the human to come here, and there was nothing to do
            a.refused_for = None
            self._mistake(a, k, b)
        self._replan.add(a.name)

    def _begin(self, a: _Agent, k: int, kind: str, b: int) -> None:
        if kind == CARRY:
            v = next(v for v in self.victims_at[b] if self.victim_state[v] == TREATED)
            self.victim_state[v] = CARRIED
            a.victim = v
            self._gev.append(
                self._event(k, "subtask_start", a.name, {"task": CARRY, "building": b, "victim": v})
            )
            self._start_move(a, k, SHELTER, self.settings.robot_carry_speed, carrying=True)
        else:
            self._start_work(a, k, kind, b)

    def _mistake(self, a: _Agent, k: int, b: int | None) -> None:
        """Apology / denial (SPEC §4) after an outcome that went wrong because of `a`'s choice.

        Two such outcomes: `a` refused an instruction to keep its target `b` and then gave `b`
        up (or found nothing to do there); or the trial failed after `a` refused the human at
        least once (`b` is None).
        """
        if "apology" in a.repair:
            strategy = "apology"
            if b is None:
                text = "I'm sorry. I overrode your instructions, and the mission failed."
            else:
                text = (
                    f"I'm sorry. I chose Building {b} over your instruction, and it was the "
                    "wrong decision."
                )
        elif "denial" in a.repair:
            strategy = "denial"
            if b is None:
                text = "The mission failed, but not because of my decisions."
            else:
                text = (
                    f"I did not finish at Building {b}: the situation changed. My decision was "
                    "not at fault."
                )
        else:
            return
        if b is None:  # at the outcome: now, there is no later
            self._emit(RelationalEvent(k / self._rate, a.name, HUMAN, REPAIR), text, strategy, {})
        else:  # like a reply, so it never overtakes the refusal it is about
            reply = (REPAIR, text, strategy, {"building": b})
            self._replies.append((k + self._reply_ticks, a.name, reply))

    def _obey(self, a: _Agent, k: int, b: int) -> None:
        a.held = b
        a.task, a.task_building = INSTRUCTED, b
        a.refused_for = None
        if self.gas_robot == a.name:
            self.gas_robot = None
            self._changed = True  # the other robot may have to take over the gas
        if a.activity in (EXTINGUISH, SEARCH, SHUT) and a.work_building != b:
            # obeying "regardless of its own mission": it drops the sub-task (progress is lost)
            kind, where = a.work, a.work_building
            del self._busy[(kind, where)]
            a.activity, a.work, a.due = IDLE, None, math.inf
            self._gev.append(
                self._event(k, "subtask_abort", a.name, {"task": kind, "building": where})
            )
        if a.activity in (IDLE, MOVING):
            if a.location == b:
                self._robot_act(a, k)
            else:
                self._start_move(a, k, b, self.settings.robot_speed)
        # a robot carrying a victim delivers it first; one working at X goes on (see _complete)

    def _need(self, a: _Agent, k: int) -> float:
        """Seconds robot `a` needs to shut the leak: finish what it does, go, (extinguish,) shut."""
        s = self.settings
        if a.activity == CARRYING:
            busy = (a.due - k) / self._rate
            frm: tuple[float, float] = self._xy[SHELTER]
        elif a.activity in (IDLE, MOVING):
            busy = 0.0
            frm = self.position(a.name, k)
        else:
            busy = (a.due - k) / self._rate
            frm = (a.x, a.y)
        extra = s.shut_gas_duration + (
            s.extinguish_duration if self.fire[self.gas_building] else 0.0
        )
        return busy + self._dist(frm, self.gas_building) / s.robot_speed + extra

    def _raise_alarm(self, k: int, reason: str) -> None:
        self.alarm = True
        self._changed = True
        self._gev.append(
            self._event(k, "gas_alarm", None, {"reason": reason, "density": self.density(k)})
        )

    def _check_alarm(self, k: int) -> None:
        """Priority (1)'s time test; schedules the next test when the leak is not yet urgent."""
        free = [a for a in self._robot_agents if a.held is None]
        if not free:
            self._alarm_check = math.inf  # re-tested when a robot is released (a re-plan)
            return
        need = min(self._need(a, k) for a in free)
        slack = (self.scenario.explosion_time - k / self._rate) - (
            need + self.settings.gas_safety_margin
        )
        if slack <= 0:
            self._raise_alarm(k, "time")
        else:
            # slack falls by at most 2 s per s (time passes, a robot moves away at full speed)
            self._alarm_check = k + max(1, math.floor(slack / 2 * self._rate))

    def _assign_gas(self, k: int) -> None:
        """Priority (1): one robot, the free one that can shut the leak first, owns the gas."""
        if not self.leak_open:
            self.gas_robot = None
            return
        if not self.alarm or (SHUT, self.gas_building) in self._busy:
            return
        current = self.agents[self.gas_robot] if self.gas_robot else None
        if current is not None and current.held is None:
            return
        free = [a for a in self._robot_agents if a.held is None]
        if not free:
            self.gas_robot = None
            return
        best = min(free, key=lambda a: (self._need(a, k), a.name))
        self.gas_robot = best.name
        self._gev.append(
            self._event(k, "gas_assigned", best.name, {"need": round(self._need(best, k), 4)})
        )

    def _plan_robots(self, k: int) -> None:
        for _ in range(8):  # a plan can finish something at once; settle within the tick
            if self.leak_open and not self.alarm:
                self._check_alarm(k)
            self._assign_gas(k)
            changed, self._changed = self._changed, False
            replan, self._replan = self._replan, set()
            # the gas robot plans last, so the other robot has already left the gas building
            order = sorted(self._robot_agents, key=lambda a: a.name == self.gas_robot)
            for a in order:
                if a.held is not None or a.activity not in (IDLE, MOVING):
                    continue
                if changed or a.name in replan:
                    self._plan(a, k)
            if not self._changed and not self._replan:
                return

    def _plan(self, a: _Agent, k: int) -> None:
        """SPEC §1 robot reasoning: the five priorities, never the other robot's target."""
        others = {
            (o.held if o.held is not None else o.task_building)
            for o in self._robot_agents
            if o is not a
        }
        here = self.position(a.name, k) if a.activity == MOVING else (a.x, a.y)
        choice: tuple[str, int | str] | None = None
        gas = self.gas_building
        if (
            self.alarm
            and self.leak_open
            and self.gas_robot == a.name
            and (SHUT, gas) not in self._busy
            and gas not in others
        ):
            choice = (SHUT, gas)
        else:
            for kind in (CARRY, EXTINGUISH, SEARCH):
                best = None
                for b in range(1, self.n_buildings + 1):
                    if b in others or not self._can(a, kind, b):
                        continue
                    if (
                        self.alarm
                        and self.leak_open
                        and b == gas
                        and self.gas_robot not in (None, a.name)
                    ):
                        continue
                    d = self._dist(here, b)
                    if best is None or d < best[0]:
                        best = (d, b)
                if best is not None:
                    choice = (kind, best[1])
                    break
        if choice is None:
            choice = (WAIT, SHELTER)
        kind, target = choice
        if (
            a.task == kind
            and a.task_building == target
            and (a.location == target or a.dest == target)
        ):
            if a.location == target and a.activity == IDLE and kind != WAIT:
                self._robot_act(a, k)
            return
        if a.refused_for is not None and a.refused_for != target:
            # it refused the human to go to refused_for, and gives it up undone: a wrong call
            wrong, a.refused_for = a.refused_for, None
            self._mistake(a, k, wrong)
        a.task, a.task_building = kind, target
        self._gev.append(self._event(k, "robot_plan", a.name, {"task": kind, "target": target}))
        if a.location == target:
            if kind != WAIT:
                self._robot_act(a, k)
        else:
            self._start_move(a, k, target, self.settings.robot_speed)

    # -- views -----------------------------------------------------------------------------
    def _gas_view(self) -> dict | None:
        shown = any("show_critical_states" in a.repair for a in self._robot_agents)
        if shown:
            return {
                "building": self.gas_building,
                "density": round(self.density(), 4),
                "as_of": self.time,
                "shut": not self.leak_open,
                "source": "shown",
            }
        if self.gas_known is None:
            return None
        view = dict(self.gas_known)
        view["shut"] = not self.leak_open
        return view

    def _activity_view(self, a: _Agent) -> dict:
        k = self.tick
        if a.activity in (MOVING, CARRYING):
            total = a.due - a.t0
            progress = 1.0 if total <= 0 else (k - a.t0) / total
            return {
                "action": a.activity,
                "target": a.dest,
                "progress": round(progress, 4),
                "remaining": round((a.due - k) / self._rate, 4),
            }
        if a.activity in (IDLE,):
            return {"action": IDLE, "target": None, "progress": None, "remaining": None}
        total = a.due - a.work_start
        return {
            "action": a.activity,
            "target": a.work_building,
            "progress": round((k - a.work_start) / total, 4),
            "remaining": round((a.due - k) / self._rate, 4),
        }

    def _build_buildings_view(self) -> list[dict]:
        buildings = []
        for b in self.scenario.buildings:
            searched = self.searched[b.id]
            victims = None
            if searched:
                victims = [
                    {
                        "id": v,
                        "state": TREATED
                        if self.victim_state[v] == CARRIED
                        else self.victim_state[v],
                    }
                    for v in self.victims_at[b.id]
                ]
            buildings.append(
                {
                    "id": b.id,
                    "x": b.x,
                    "y": b.y,
                    "fire": self.fire[b.id],
                    "searched": searched,
                    "victims": victims,
                }
            )
        return buildings

    def human_view(self) -> dict:
        """What the participant may see (schema: docs/engine.md "Human view").

        A fresh dict each call; the entries inside (buildings, messages, positions, ...) are
        shared with other views and kept while their value does not change, so treat the view
        as read-only.
        """
        return dict(self._refresh_view())

    def human_view_patch(self, since: int | None) -> tuple[int, dict, dict]:
        """``(version, view, patch)``: the view now, and its top-level keys changed since then.

        ``version`` numbers the views this game built (it grows by one each time a value
        changes); pass it back as ``since`` next time. ``patch`` holds the keys whose value
        changed after version ``since`` (every key when ``since`` is None), so
        ``old_view.update(patch)`` gives ``view``; called once per tick it is exactly
        ``diff_view(old_view, view)``. ``view`` is the game's own dict: read-only, entries
        shared. Only what can have moved is recomputed (positions, times, progress); the rest
        is reused until the discrete change that alters it.
        """
        view = self._refresh_view()
        version = self._view_version
        if since is None:
            return version, view, dict(view)
        if since == version:
            return version, view, {}
        if since == version - 1:  # the usual case, once per tick: the last refresh's changes
            return version, view, dict(self._view_last_changes)
        changed = self._view_changed
        return version, view, {k: v for k, v in view.items() if changed[k] > since}

    def _refresh_view(self) -> dict:
        """Bring the cached view up to date; stamp each key whose value changed."""
        view = self._view
        if view is None:
            view = self._view = self._human_view_full()
            self._view_stamps = self._view_stamps_now(view)
            self._view_changed = dict.fromkeys(view, 0)
            return view
        st = self._view_stamps
        s = self.settings
        new: dict[str, Any] = {}
        tick = self.tick
        if tick != view["tick"]:
            new["tick"] = tick
            new["time"] = self.time
            new["time_left"] = max(0.0, round(s.time_limit - self.time, 4))
        wv = self._world_version
        if wv != st["buildings"]:
            st["buildings"] = wv
            if self._buildings_version != wv:
                self._buildings_view = self._build_buildings_view()
                self._buildings_version = wv
            new["buildings"] = self._buildings_view
        new["delivered"] = self.n_delivered
        gas_key = self._gas_key()
        if gas_key is None or gas_key != st["gas"]:
            st["gas"] = gas_key
            new["gas"] = self._gas_view()
        pos_key = self._positions_key()
        if pos_key is None or pos_key != st["positions"]:
            st["positions"] = pos_key
            new["positions"] = self._positions_now()
        human_key = self._human_key()
        if human_key is None or human_key != st["human"]:
            st["human"] = human_key
            h = self.human
            here = new.get("positions", view["positions"])[HUMAN]  # its rounded position
            new["human"] = {
                "x": here["x"],
                "y": here["y"],
                "location": h.location,
                **self._activity_view(h),
            }
        n = len(self._message_views)
        if n != st["messages"]:
            st["messages"] = n
            new["messages"] = list(self._message_views)  # shared entries: treat as read-only
        if self.last_rejected is not st["last_rejected"]:
            st["last_rejected"] = self.last_rejected
            new["last_rejected"] = self.last_rejected
        if self.outcome is not st["outcome"]:
            st["outcome"] = self.outcome
            new["outcome"] = None if self.outcome is None else self.outcome.to_dict()
        changes = {k: v for k, v in new.items() if view[k] != v}
        if changes:
            self._view_version += 1
            version = self._view_version
            view = self._view = {**view, **changes}  # a new dict: views handed out stay as-is
            self._view_last_changes = changes
            changed = self._view_changed
            for k in changes:
                changed[k] = version
        return view

    # What each slow key's value is a function of (None: recompute every time).
    def _gas_key(self) -> tuple | None:
        for a in self._robot_agents:
            if "show_critical_states" in a.repair:
                return None  # live density, as of now
        return (id(self.gas_known), self.gas_known, self.leak_open)

    def _positions_key(self) -> tuple | None:
        key = []
        for a in self._view_agents:
            if a.activity in (MOVING, CARRYING):
                return None
            key.append(a.x)
            key.append(a.y)
        return tuple(key)

    def _human_key(self) -> tuple | None:
        h = self.human
        if h.activity != IDLE:
            return None  # moving or in a sub-task: progress and remaining change every tick
        return (h.x, h.y, h.location)

    def _positions_now(self) -> dict:
        """``_positions_view()``, reusing the entries of agents standing where they stood."""
        k, rate, cache = self.tick, self._rate, self._position_entries
        positions = {}
        for a in self._view_agents:
            if a.activity in (MOVING, CARRYING):  # the arithmetic of position()
                d = min(a.speed * (k - a.t0) / rate, a.dist)
                positions[a.name] = {"x": round(a.x + a.ux * d, 3), "y": round(a.y + a.uy * d, 3)}
            else:
                c = cache.get(a.name)
                if c is None or c[0] != a.x or c[1] != a.y:
                    c = cache[a.name] = (a.x, a.y, {"x": round(a.x, 3), "y": round(a.y, 3)})
                positions[a.name] = c[2]
        return positions

    def _view_stamps_now(self, view: dict) -> dict[str, Any]:
        return {
            "buildings": self._world_version,
            "gas": self._gas_key(),
            "positions": self._positions_key(),
            "human": self._human_key(),
            "messages": len(self._message_views),
            "last_rejected": self.last_rejected,
            "outcome": self.outcome,
        }

    def _positions_view(self) -> dict:
        positions = {}
        for name in (HUMAN, *self.robots):
            px, py = self.position(name)
            positions[name] = {"x": round(px, 3), "y": round(py, 3)}
        return positions

    def _human_agent_view(self) -> dict:
        h = self.human
        x, y = self.position(HUMAN)
        return {
            "x": round(x, 3),
            "y": round(y, 3),
            "location": h.location,
            **self._activity_view(h),
        }

    def _human_view_full(self) -> dict:
        """The human view built from scratch, nothing cached (the reference for the cache)."""
        s = self.settings
        return {
            "schema": 1,
            "tick": self.tick,
            "time": self.time,
            "time_left": max(0.0, round(s.time_limit - self.time, 4)),
            "time_limit": s.time_limit,
            "tick_rate": s.tick_rate,
            "map_size": s.map_size,
            "building_size": s.building_size,
            "robots": list(self.robots),
            "shelter": {"x": self.scenario.shelter[0], "y": self.scenario.shelter[1]},
            "buildings": self._build_buildings_view(),
            "delivered": self.n_delivered,
            "gas": self._gas_view(),
            "positions": self._positions_view(),
            "human": self._human_agent_view(),
            "messages": list(self._message_views),
            "last_rejected": self.last_rejected,
            "outcome": None if self.outcome is None else self.outcome.to_dict(),
        }

    def full_state(self) -> dict:
        """Everything, for the experimenter: the human view plus what only robots know."""
        view = self.human_view()
        agents = {}
        for name, a in self.agents.items():
            px, py = self.position(name)
            entry: dict[str, Any] = {
                "x": round(px, 3),
                "y": round(py, 3),
                "location": a.location,
                "carrying": a.victim if a.activity == CARRYING else None,
                **self._activity_view(a),
            }
            if name != HUMAN:
                entry.update(
                    task=a.task,
                    task_target=a.task_building,
                    held=a.held,
                    autonomy=a.autonomy,
                    repair=sorted(a.repair),
                )
            agents[name] = entry
        view.update(
            seed=self.seed,
            scenario=self.scenario.to_dict(),
            agents=agents,
            victims=[
                {
                    "id": v,
                    "building": self.victim_building[v],
                    "injured": self.victim_injured[v],
                    "state": st,
                }
                for v, st in self.victim_state.items()
            ],
            gas_truth={
                "building": self.gas_building,
                "density": round(self.density(), 4),
                "open": self.leak_open,
                "alarm": self.alarm,
                "assigned": self.gas_robot,
                "explosion_time": self.scenario.explosion_time,
            },
            human_gas=view["gas"],
        )
        return view


def _check_level(level: float) -> None:
    if isinstance(level, bool) or not isinstance(level, int | float) or not 0.0 <= level <= 1.0:
        raise ValueError(f"autonomy level must be a number in [0, 1], got {level!r}")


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
    "Message",
    "Outcome",
    "StepResult",
    "replay",
]
