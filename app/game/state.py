"""The game's state: the agents, the world as it is, and the per-step buffers.

`GameState` holds every value of one trial and the small helpers every part of the engine uses
(time, geometry, logging an event, emitting a message). The parts that change it live in their
own modules: `subtasks` (movement and sub-tasks), `planner` (robot reasoning), `dialogue`
(commands and replies), `views` (what the human sees), and `engine` (the tick).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import Any

from app.constants import SeedStream
from app.game.inputs import Input
from app.game.scenario import SHELTER, Scenario, child_rng
from app.game.settings import GameSettings
from app.game.types import (
    CARRYING,
    EXTINGUISH,
    IDLE,
    MOVING,
    SEARCH,
    SHUT,
    TREAT,
    GameEvent,
    Message,
    Outcome,
)
from app.trust.events import HUMAN, ROBOTS, RelationalEvent


class Agent:
    """The human or a robot: where it is, what it does, and (robots) what it plans."""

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
        self.due: float = math.inf  # tick of the next arrival / sub-task end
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


def check_level(level: float) -> None:
    if isinstance(level, bool) or not isinstance(level, int | float) or not 0.0 <= level <= 1.0:
        raise ValueError(f"autonomy level must be a number in [0, 1], got {level!r}")


class GameState:
    """One trial's state. `autonomy` maps each robot to its level in [0, 1] (alpha = 1 - level)."""

    def __init__(
        self,
        scenario: Scenario,
        settings: GameSettings,
        autonomy: Mapping[str, float],
        seed: int | None = None,
    ) -> None:
        self.scenario = scenario
        self.settings = settings
        self.wording = settings.wording
        self.seed = scenario.seed if seed is None else int(seed)
        self.robots: tuple[str, ...] = ROBOTS
        for robot in self.robots:
            if robot not in autonomy:
                raise ValueError(f"autonomy is missing robot {robot!r}")
        for robot, level in autonomy.items():
            if robot not in self.robots:
                raise ValueError(f"unknown robot {robot!r} in autonomy; robots are {ROBOTS}")
            check_level(level)
        s = settings
        self.tick_rate = s.tick_rate
        self.obey_rng = child_rng(self.seed, SeedStream.OBEY)
        self.tick = 0
        n = len(scenario.buildings)
        self.n_buildings = n
        self.xy: dict[int | str, tuple[float, float]] = {SHELTER: scenario.shelter}
        for b in scenario.buildings:
            self.xy[b.id] = (b.x, b.y)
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
        self.explosion_tick = math.ceil(scenario.explosion_time * self.tick_rate - 1e-9)
        self.density_tick = math.ceil(
            s.gas_replan_density * scenario.explosion_time * self.tick_rate - 1e-9
        )
        self.alarm_check: float = 0  # tick of the next time-based priority-(1) check
        self.limit_tick = s.time_limit_ticks
        self.reply_ticks = round(s.reply_delay * self.tick_rate)
        self.resend_ticks = round(s.resend_window * self.tick_rate)
        self.durations = {
            EXTINGUISH: s.ticks(s.extinguish_duration),
            SEARCH: s.ticks(s.search_duration),
            TREAT: s.ticks(s.treat_duration),
            SHUT: s.ticks(s.shut_gas_duration),
        }
        #: who is doing which exclusive sub-task where: (kind, building) -> actor
        self.busy: dict[tuple[str, int], str] = {}
        self.treating: set[int] = set()  # victims being treated
        #: bumped at every completion (arrival, sub-task end): what depends on the world is stale
        self.world_version = 0

        sx, sy = scenario.shelter
        self.human = Agent(HUMAN, sx, sy, s.human_speed)
        self.agents: dict[str, Agent] = {HUMAN: self.human}
        for robot in self.robots:
            agent = Agent(robot, sx, sy, s.robot_speed)
            agent.autonomy = float(autonomy[robot])
            self.agents[robot] = agent
        self.robot_agents = [self.agents[r] for r in self.robots]

        self.replies: deque[tuple[int, str, Any]] = deque()  # (due tick, robot, reply)
        self.outcome: Outcome | None = None
        self.relational_log: list[RelationalEvent] = []
        self.message_log: list[Message] = []
        self.message_views: list[dict] = []  # message_log as dicts, for the views
        self.game_log: list[GameEvent] = []
        self.input_log: list[tuple[int, Input]] = []
        self.last_rejected: dict[str, Any] | None = None
        #: the open attention question as the view shows it ({"index", "since", "until"}), else None
        self.presence: dict | None = None
        # per-step buffers: what the tick being stepped produced, and what must re-plan
        self.step_relational: list[RelationalEvent] = []
        self.step_events: list[GameEvent] = []
        self.step_messages: list[Message] = []
        self.world_changed = False
        self.replan: set[str] = set()

    # -- reading ---------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.tick / self.tick_rate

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
        return min(1.0, k / self.tick_rate / self.scenario.explosion_time)

    def gas_shown(self) -> bool:
        """Whether a robot shows the gas on the human's map (`show_critical_states`)."""
        # a loop, not any() over a generator: this runs once or twice a tick in every room
        for a in self.robot_agents:  # noqa: SIM110 (see above)
            if "show_critical_states" in a.repair:
                return True
        return False

    def position(self, name: str, tick: int | None = None) -> tuple[float, float]:
        """Where agent `name` is at `tick` (default now)."""
        a = self.agents[name]
        k = self.tick if tick is None else tick
        if a.activity in (MOVING, CARRYING):
            s = min(a.speed * (k - a.t0) / self.tick_rate, a.dist)
            return (a.x + a.ux * s, a.y + a.uy * s)
        return (a.x, a.y)

    def dist_to(self, xy: tuple[float, float], target: int | str) -> float:
        tx, ty = self.xy[target]
        return math.hypot(tx - xy[0], ty - xy[1])

    # -- recording -------------------------------------------------------------------------
    def event(self, k: int, kind: str, actor: str | None, data: dict | None = None) -> GameEvent:
        return GameEvent(k, k / self.tick_rate, kind, actor, data or {})

    def emit(self, event: RelationalEvent, text: str, strategy: str | None, data: dict) -> None:
        message = Message(event, text, strategy, data)
        self.step_relational.append(event)
        self.step_messages.append(message)
        self.message_views.append(message.to_dict())

    def learn_gas(self, k: int, source: str, density: float | None) -> None:
        known = self.gas_known
        if known is None or density is not None:
            first = known is None
            self.gas_known = {
                "building": self.gas_building,
                "density": density,
                "as_of": k / self.tick_rate if density is not None else None,
                "source": source if known is None else known["source"],
            }
            if first:
                self.step_events.append(self.event(k, "gas_learned", HUMAN, {"source": source}))


__all__ = ["Agent", "GameState", "check_level"]
