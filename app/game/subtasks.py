"""Movement and sub-tasks: starting them, and completing whatever falls due at a tick.

Positions are not stepped: a movement records where and when it started, and `position()`
interpolates. A completion changes the world (`world_version` goes up) and hands a robot back
to its planner (`_robot_act`, or a re-plan).
"""

from __future__ import annotations

import math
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


class Subtasks(GameState):
    def _robot_act(self, a: Agent, k: int) -> None:
        """Robot `a` stands at its target: what it does next (the planner's decision)."""
        raise NotImplementedError

    def _start_move(
        self, a: Agent, k: int, dest: int | str, speed: float, carrying: bool = False
    ) -> None:
        x, y = self.position(a.name, k)
        tx, ty = self.xy[dest]
        dist = math.hypot(tx - x, ty - y)
        a.x, a.y, a.t0, a.speed, a.dest, a.location = x, y, k, speed, dest, None
        a.dist = dist
        if dist > 0:
            a.ux, a.uy = (tx - x) / dist, (ty - y) / dist
        else:
            a.ux = a.uy = 0.0
        a.activity = CARRYING if carrying else MOVING
        a.due = k + math.ceil(dist / speed * self.tick_rate - 1e-9)
        if not carrying:
            self.step_events.append(
                self.event(
                    k, "move", a.name, {"target": dest, "arrive_time": a.due / self.tick_rate}
                )
            )
        if a.due <= k:
            self._complete(a, k)

    def _start_work(self, a: Agent, k: int, kind: str, b: int, victim: int | None = None) -> None:
        a.activity = a.work = kind
        a.work_building, a.victim, a.work_start = b, victim, k
        a.due = k + self.durations[kind]
        if victim is not None:
            self.treating.add(victim)
        else:
            self.busy[(kind, b)] = a.name
        data: dict[str, Any] = {
            "task": kind,
            "building": b,
            "duration": self.durations[kind] / self.tick_rate,
        }
        if victim is not None:
            data["victim"] = victim
        self.step_events.append(self.event(k, "subtask_start", a.name, data))

    def _complete(self, a: Agent, k: int) -> None:
        """Whatever agent `a` had due now: an arrival, a delivery or a sub-task's end."""
        activity = a.activity
        a.due = math.inf
        self.world_version += 1
        if activity in (MOVING, CARRYING):
            self._arrive(a, k, activity == CARRYING)
            return
        kind, b, v = a.work, a.work_building, a.victim
        assert kind is not None and b is not None
        a.activity, a.work, a.victim = IDLE, None, None
        data: dict[str, Any] = {"task": kind, "building": b}
        if v is not None:
            data["victim"] = v
        self.step_events.append(self.event(k, "subtask_finish", a.name, data))
        self.world_changed = True
        if kind == EXTINGUISH:
            self.fire[b] = False
            self.step_events.append(self.event(k, "fire_out", a.name, {"building": b}))
        elif kind == SEARCH:
            del self.busy[(SEARCH, b)]
            self.searched[b] = True
            self.n_searched += 1
            revealed = []
            for victim in self.victims_at[b]:
                injured = self.victim_injured[victim]
                self.victim_state[victim] = INJURED if injured else UNINJURED
                revealed.append({"id": victim, "injured": injured})
            self.step_events.append(
                self.event(k, "victims_revealed", a.name, {"building": b, "victims": revealed})
            )
            if a is self.human and b == self.gas_building:
                self.learn_gas(k, "search", self.density(k))
        elif kind == TREAT:
            assert v is not None
            self.treating.discard(v)
            self.victim_state[v] = TREATED
            self.step_events.append(
                self.event(k, "victim_treated", a.name, {"victim": v, "building": b})
            )
        elif kind == SHUT:
            del self.busy[(SHUT, b)]
            self.leak_open = False
            self.shut_tick = k
            self.step_events.append(
                self.event(k, "gas_shut", a.name, {"building": b, "density": self.density(k)})
            )
        if a is not self.human:
            if a.held is not None:
                self._robot_act(a, k)
            else:
                self.replan.add(a.name)

    def _arrive(self, a: Agent, k: int, carrying: bool) -> None:
        assert a.dest is not None
        a.x, a.y = self.xy[a.dest]
        a.location, a.activity = a.dest, IDLE
        if carrying:
            v = a.victim
            assert v is not None
            a.victim = None
            self.victim_state[v] = DELIVERED
            self.n_delivered += 1
            self.step_events.append(
                self.event(k, "subtask_finish", a.name, {"task": CARRY, "victim": v})
            )
            self.step_events.append(self.event(k, "victim_delivered", a.name, {"victim": v}))
            self.world_changed = True
            if a.held is not None:
                self._robot_act(a, k)
            else:
                self.replan.add(a.name)
            return
        self.step_events.append(self.event(k, "arrive", a.name, {"location": a.location}))
        if a is not self.human:
            self._robot_act(a, k)


__all__ = ["Subtasks"]
