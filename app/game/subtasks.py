"""Movement and sub-tasks: starting them, and completing whatever falls due at a tick.

Positions are not stepped: a movement records where and when it started, and `position()`
interpolates. A completion changes the world (`world_version` goes up) and hands a robot back
to its planner (`robot_ready`, or a re-plan).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from app.game.state import Agent, GameState
from app.game.types import (
    CARRY,
    CARRYING,
    DELIVERED,
    EXTINGUISH,
    IDLE,
    INJURED,
    MOVING,
    SEARCH,
    SHUT,
    TREAT,
    TREATED,
    UNINJURED,
)


class Subtasks:
    """Movement and sub-tasks of the agents in `state`. A robot that stands at its target, or
    has finished what it did there while holding an instruction, goes to `robot_ready` (the
    planner's `robot_act`: what it does next)."""

    def __init__(self, state: GameState, robot_ready: Callable[[Agent, int], None]) -> None:
        self._state = state
        self._robot_ready = robot_ready

    def start_move(
        self, a: Agent, k: int, dest: int | str, speed: float, carrying: bool = False
    ) -> None:
        g = self._state
        x, y = g.position(a.name, k)
        tx, ty = g.xy[dest]
        dist = math.hypot(tx - x, ty - y)
        a.x, a.y, a.t0, a.speed, a.dest, a.location = x, y, k, speed, dest, None
        a.dist = dist
        if dist > 0:
            a.ux, a.uy = (tx - x) / dist, (ty - y) / dist
        else:
            a.ux = a.uy = 0.0
        a.activity = CARRYING if carrying else MOVING
        a.due = k + math.ceil(dist / speed * g.tick_rate - 1e-9)
        if not carrying:
            g.step_events.append(
                g.event(k, "move", a.name, {"target": dest, "arrive_time": a.due / g.tick_rate})
            )
        if a.due <= k:
            self.complete(a, k)

    def start_work(self, a: Agent, k: int, kind: str, b: int, victim: int | None = None) -> None:
        g = self._state
        a.activity = a.work = kind
        a.work_building, a.victim, a.work_start = b, victim, k
        a.due = k + g.durations[kind]
        if victim is not None:
            g.treating.add(victim)
        else:
            g.busy[(kind, b)] = a.name
        data: dict[str, Any] = {
            "task": kind,
            "building": b,
            "duration": g.durations[kind] / g.tick_rate,
        }
        if victim is not None:
            data["victim"] = victim
        g.step_events.append(g.event(k, "subtask_start", a.name, data))

    def complete(self, a: Agent, k: int) -> None:
        """Whatever agent `a` had due now: an arrival, a delivery or a sub-task's end."""
        g = self._state
        activity = a.activity
        a.due = math.inf
        g.world_version += 1
        if activity in (MOVING, CARRYING):
            self._arrive(a, k, activity == CARRYING)
            return
        kind, b, v = a.work, a.work_building, a.victim
        assert kind is not None and b is not None
        a.activity, a.work, a.victim = IDLE, None, None
        data: dict[str, Any] = {"task": kind, "building": b}
        if v is not None:
            data["victim"] = v
        g.step_events.append(g.event(k, "subtask_finish", a.name, data))
        g.world_changed = True
        if kind == EXTINGUISH:
            g.fire[b] = False
            g.step_events.append(g.event(k, "fire_out", a.name, {"building": b}))
        elif kind == SEARCH:
            del g.busy[(SEARCH, b)]
            g.searched[b] = True
            g.n_searched += 1
            revealed = []
            for victim in g.victims_at[b]:
                injured = g.victim_injured[victim]
                g.victim_state[victim] = INJURED if injured else UNINJURED
                revealed.append({"id": victim, "injured": injured})
            g.step_events.append(
                g.event(k, "victims_revealed", a.name, {"building": b, "victims": revealed})
            )
            if a is g.human and b == g.gas_building:
                g.learn_gas(k, "search", g.density(k))
        elif kind == TREAT:
            assert v is not None
            g.treating.discard(v)
            g.victim_state[v] = TREATED
            g.step_events.append(g.event(k, "victim_treated", a.name, {"victim": v, "building": b}))
        elif kind == SHUT:
            del g.busy[(SHUT, b)]
            g.leak_open = False
            g.shut_tick = k
            g.step_events.append(
                g.event(k, "gas_shut", a.name, {"building": b, "density": g.density(k)})
            )
        if a is not g.human:
            if a.held is not None:
                self._robot_ready(a, k)
            else:
                g.replan.add(a.name)

    def _arrive(self, a: Agent, k: int, carrying: bool) -> None:
        g = self._state
        assert a.dest is not None
        a.x, a.y = g.xy[a.dest]
        a.location, a.activity = a.dest, IDLE
        if carrying:
            v = a.victim
            assert v is not None
            a.victim = None
            g.victim_state[v] = DELIVERED
            g.n_delivered += 1
            g.step_events.append(g.event(k, "subtask_finish", a.name, {"task": CARRY, "victim": v}))
            g.step_events.append(g.event(k, "victim_delivered", a.name, {"victim": v}))
            g.world_changed = True
            if a.held is not None:
                self._robot_ready(a, k)
            else:
                g.replan.add(a.name)
            return
        g.step_events.append(g.event(k, "arrive", a.name, {"location": a.location}))
        if a is not g.human:
            self._robot_ready(a, k)


__all__ = ["Subtasks"]
