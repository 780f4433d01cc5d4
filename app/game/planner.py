"""Robot reasoning (SPEC §1): the five priorities, the gas alarm and its owner, obeying a held
instruction, and owning up to a wrong call (apology / denial, SPEC §4).

A robot re-plans only at a discrete change (a completion, a plan that ends at once, an
instruction), never per tick; `plan_robots` settles every re-plan due within the tick.
"""

from __future__ import annotations

import math
from typing import Protocol

from app.game.scenario import SHELTER
from app.game.state import Agent, GameState
from app.game.types import (
    CARRIED,
    CARRY,
    CARRYING,
    EXTINGUISH,
    IDLE,
    INSTRUCTED,
    MOVING,
    SEARCH,
    SHUT,
    TREATED,
    WAIT,
)
from app.trust.events import HUMAN, REPAIR, RelationalEvent


class Moves(Protocol):
    """What the planner needs to set robots going (`app.game.subtasks.Subtasks` has it)."""

    def start_move(
        self, a: Agent, k: int, dest: int | str, speed: float, carrying: bool = False
    ) -> None:
        """Agent `a` starts walking (or carrying a victim) to `dest` at tick `k`."""

    def start_work(self, a: Agent, k: int, kind: str, b: int, victim: int | None = None) -> None:
        """Agent `a` starts sub-task `kind` at building `b` at tick `k`."""


class Planner:
    """The reasoning of the robots in `state`; they move and work through `moves`."""

    def __init__(self, state: GameState, moves: Moves) -> None:
        self._state = state
        self._moves = moves

    def _can(self, a: Agent, kind: str, b: int) -> bool:
        """Whether robot `a` could start `kind` at building `b` (ignoring where it is)."""
        g = self._state
        if kind == EXTINGUISH:
            return g.fire[b] and (EXTINGUISH, b) not in g.busy
        if g.fire[b]:
            return False
        if kind == SEARCH:
            return not g.searched[b] and (SEARCH, b) not in g.busy
        if kind == SHUT:
            return b == g.gas_building and g.leak_open and (SHUT, b) not in g.busy
        if kind == CARRY:
            return any(g.victim_state[v] == TREATED for v in g.victims_at[b])
        return False

    def robot_act(self, a: Agent, k: int) -> None:
        """Robot `a` stands at its target: start the next thing it can do there, or re-plan."""
        g = self._state
        b = a.location
        if a.held is not None:
            if b != a.held:
                self._moves.start_move(a, k, a.held, g.settings.robot_speed)
                return
            for kind in (EXTINGUISH, SEARCH, SHUT, CARRY):
                if self._can(a, kind, b):
                    self._begin(a, k, kind, b)
                    return
            g.step_events.append(g.event(k, "instruction_done", a.name, {"building": b}))
            a.held = None
            a.task = a.task_building = None
            g.replan.add(a.name)
            return
        if not isinstance(b, int) or b != a.task_building:
            if a.task == WAIT and b == SHELTER:
                return
            g.replan.add(a.name)
            return
        assert a.task is not None
        chain = (EXTINGUISH, SHUT) if a.task == SHUT else (a.task,)
        for kind in chain:
            if self._can(a, kind, b):
                a.refused_for = None
                self._begin(a, k, kind, b)
                return
        if a.refused_for == b:  # it refused the human to come here, and there was nothing to do
            a.refused_for = None
            self.mistake(a, k, b)
        g.replan.add(a.name)

    def _begin(self, a: Agent, k: int, kind: str, b: int) -> None:
        g = self._state
        if kind == CARRY:
            v = next(v for v in g.victims_at[b] if g.victim_state[v] == TREATED)
            g.victim_state[v] = CARRIED
            a.victim = v
            g.step_events.append(
                g.event(k, "subtask_start", a.name, {"task": CARRY, "building": b, "victim": v})
            )
            self._moves.start_move(a, k, SHELTER, g.settings.robot_carry_speed, carrying=True)
        else:
            self._moves.start_work(a, k, kind, b)

    def mistake(self, a: Agent, k: int, b: int | None) -> None:
        """Apology / denial (SPEC §4) after an outcome that went wrong because of `a`'s choice.

        Two such outcomes: `a` refused an instruction to keep its target `b` and then gave `b`
        up (or found nothing to do there); or the trial failed after `a` refused the human at
        least once (`b` is None).
        """
        g = self._state
        if "apology" in a.repair:
            strategy = "apology"
        elif "denial" in a.repair:
            strategy = "denial"
        else:
            return
        w = g.wording
        if b is None:  # at the outcome: now, there is no later
            text = w.say(f"{strategy}_failure")
            g.emit(RelationalEvent(k / g.tick_rate, a.name, HUMAN, REPAIR), text, strategy, {})
        else:  # like a reply, so it never overtakes the refusal it is about
            text = w.say(f"{strategy}_building", building=b)
            reply = (REPAIR, text, strategy, {"building": b})
            g.replies.append((k + g.reply_ticks, a.name, reply))

    def obey(self, a: Agent, k: int, b: int) -> None:
        g = self._state
        a.held = b
        a.task, a.task_building = INSTRUCTED, b
        a.refused_for = None
        if g.gas_robot == a.name:
            g.gas_robot = None
            g.world_changed = True  # the other robot may have to take over the gas
        if a.activity in (EXTINGUISH, SEARCH, SHUT) and a.work_building != b:
            # obeying "regardless of its own mission": it drops the sub-task (progress is lost)
            kind, where = a.work, a.work_building
            assert kind is not None and where is not None
            del g.busy[(kind, where)]
            a.activity, a.work, a.due = IDLE, None, math.inf
            g.step_events.append(
                g.event(k, "subtask_abort", a.name, {"task": kind, "building": where})
            )
        if a.activity in (IDLE, MOVING):
            if a.location == b:
                self.robot_act(a, k)
            else:
                self._moves.start_move(a, k, b, g.settings.robot_speed)
        # a robot carrying a victim delivers it first; one working at X goes on (see _complete)

    # -- priority (1): the gas -------------------------------------------------------------
    def _need(self, a: Agent, k: int) -> float:
        """Seconds robot `a` needs to shut the leak: finish what it does, go, (extinguish,) shut."""
        g = self._state
        s = g.settings
        if a.activity == CARRYING:
            busy = (a.due - k) / g.tick_rate
            frm: tuple[float, float] = g.xy[SHELTER]
        elif a.activity in (IDLE, MOVING):
            busy = 0.0
            frm = g.position(a.name, k)
        else:
            busy = (a.due - k) / g.tick_rate
            frm = (a.x, a.y)
        extra = s.shut_gas_duration + (s.extinguish_duration if g.fire[g.gas_building] else 0.0)
        return busy + g.dist_to(frm, g.gas_building) / s.robot_speed + extra

    def raise_alarm(self, k: int, reason: str) -> None:
        g = self._state
        g.alarm = True
        g.world_changed = True
        g.step_events.append(
            g.event(k, "gas_alarm", None, {"reason": reason, "density": g.density(k)})
        )

    def check_alarm(self, k: int) -> None:
        """Priority (1)'s time test; schedules the next test when the leak is not yet urgent."""
        g = self._state
        free = [a for a in g.robot_agents if a.held is None]
        if not free:
            g.alarm_check = math.inf  # re-tested when a robot is released (a re-plan)
            return
        need = min(self._need(a, k) for a in free)
        slack = (g.scenario.explosion_time - k / g.tick_rate) - (
            need + g.settings.gas_safety_margin
        )
        if slack <= 0:
            self.raise_alarm(k, "time")
        else:
            # slack falls by at most 2 s per s (time passes, a robot moves away at full speed)
            g.alarm_check = k + max(1, math.floor(slack / 2 * g.tick_rate))

    def _assign_gas(self, k: int) -> None:
        """Priority (1): one robot, the free one that can shut the leak first, owns the gas."""
        g = self._state
        if not g.leak_open:
            g.gas_robot = None
            return
        if not g.alarm or (SHUT, g.gas_building) in g.busy:
            return
        current = g.agents[g.gas_robot] if g.gas_robot else None
        if current is not None and current.held is None:
            return
        free = [a for a in g.robot_agents if a.held is None]
        if not free:
            g.gas_robot = None
            return
        best = min(free, key=lambda a: (self._need(a, k), a.name))
        g.gas_robot = best.name
        g.step_events.append(
            g.event(k, "gas_assigned", best.name, {"need": round(self._need(best, k), 4)})
        )

    # -- planning --------------------------------------------------------------------------
    def plan_robots(self, k: int) -> None:
        g = self._state
        for _ in range(8):  # a plan can finish something at once; settle within the tick
            if g.leak_open and not g.alarm:
                self.check_alarm(k)
            self._assign_gas(k)
            changed, g.world_changed = g.world_changed, False
            replan, g.replan = g.replan, set()
            # the gas robot plans last, so the other robot has already left the gas building
            order = sorted(g.robot_agents, key=lambda a: a.name == g.gas_robot)
            for a in order:
                if a.held is not None or a.activity not in (IDLE, MOVING):
                    continue
                if changed or a.name in replan:
                    self._plan(a, k)
            if not g.world_changed and not g.replan:
                return

    def _choose(self, a: Agent, k: int) -> tuple[str, int | str]:
        """SPEC §1 robot reasoning: the five priorities, never the other robot's target."""
        g = self._state
        others = {
            (o.held if o.held is not None else o.task_building)
            for o in g.robot_agents
            if o is not a
        }
        here = g.position(a.name, k) if a.activity == MOVING else (a.x, a.y)
        gas = g.gas_building
        if (
            g.alarm
            and g.leak_open
            and g.gas_robot == a.name
            and (SHUT, gas) not in g.busy
            and gas not in others
        ):
            return (SHUT, gas)
        for kind in (CARRY, EXTINGUISH, SEARCH):
            best: tuple[float, int] | None = None
            for b in range(1, g.n_buildings + 1):
                if b in others or not self._can(a, kind, b):
                    continue
                if g.alarm and g.leak_open and b == gas and g.gas_robot not in (None, a.name):
                    continue
                d = g.dist_to(here, b)
                if best is None or d < best[0]:
                    best = (d, b)
            if best is not None:
                return (kind, best[1])
        return (WAIT, SHELTER)

    def _plan(self, a: Agent, k: int) -> None:
        g = self._state
        kind, target = self._choose(a, k)
        if (
            a.task == kind
            and a.task_building == target
            and (a.location == target or a.dest == target)
        ):
            if a.location == target and a.activity == IDLE and kind != WAIT:
                self.robot_act(a, k)
            return
        if a.refused_for is not None and a.refused_for != target:
            # it refused the human to go to refused_for, and gives it up undone: a wrong call
            wrong, a.refused_for = a.refused_for, None
            self.mistake(a, k, wrong)
        a.task, a.task_building = kind, target
        g.step_events.append(g.event(k, "robot_plan", a.name, {"task": kind, "target": target}))
        if a.location == target:
            if kind != WAIT:
                self.robot_act(a, k)
        else:
            self._moves.start_move(a, k, target, g.settings.robot_speed)


__all__ = ["Planner"]
