"""What a synthetic human does with its own hands, and what it can tell from the view alone.

Shared by both synthetic humans (`app.game.scripted_human.ScriptedHuman` and the participant
model's `app.participants.player.TrialPlayer`); everything here reads only the human view
(`Game.human_view()`, the dict the websocket server sends), never the game:

- `next_action(view, robots)`: its own play — shut the gas leak it knows of, treat, search,
  or move on (leaving far buildings to the faster robots);
- `Pace`: when it is ready to act again — a reaction time after each arrival or finished
  sub-task, and the time a command costs it;
- `known_gas`, `needs_nobody`, `robot_at`, `heading_for`: what it can tell of the world.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np

from app.game.inputs import Input, Move, Search, ShutGas, Treat
from app.game.scenario import SHELTER

View = Mapping[str, Any]
Building = Mapping[str, Any]

#: how close (map units) counts as standing at a place
AT = 1e-6


def known_gas(view: View) -> int | None:
    """The open gas leak the view shows (found, told or shown), else None."""
    gas = view.get("gas")
    if gas is None or gas.get("shut"):
        return None
    return int(gas["building"])


def needs_nobody(b: Building, gas: int | None = None) -> bool:
    """Whether building `b` needs nobody, as far as the human can tell (`gas`: the known leak)."""
    if gas == b["id"]:
        return False
    return (
        b["searched"]
        and not b["fire"]
        and not any(v["state"] in ("injured", "treated") for v in b["victims"] or [])
    )


def robot_at(view: View, b: Building, robots: Sequence[str]) -> str | None:
    """The first of `robots` standing at building `b`, else None."""
    for r in robots:
        p = view["positions"][r]
        if abs(p["x"] - b["x"]) < AT and abs(p["y"] - b["y"]) < AT:
            return r
    return None


def heading_for(
    buildings: Sequence[Building], pos: tuple[float, float], prev: tuple[float, float]
) -> Building | None:
    """The building an agent at `pos` (at `prev` one view before) stands at or heads for.

    Standing still: the building it stands at. Moving: the first building ahead of it (in the
    view's order) within 0.5 of its line of travel. None if there is none.
    """
    dx, dy = pos[0] - prev[0], pos[1] - prev[1]
    step = math.hypot(dx, dy)
    for b in buildings:
        bx, by = b["x"] - pos[0], b["y"] - pos[1]
        if step < 1e-9:
            if abs(bx) < AT and abs(by) < AT:
                return b
            continue
        along = (bx * dx + by * dy) / step
        if along > 0 and abs(bx * dy - by * dx) / step < 0.5:
            return b
    return None


def next_action(view: View, robots: Sequence[str]) -> Input | None:
    """The human's own next action (None: carry on / nothing to do), from the view alone."""
    human = view["human"]
    if human["action"] not in ("idle", "moving"):
        return None  # busy with a sub-task
    here = human["location"]
    buildings = {b["id"]: b for b in view["buildings"]}
    gas = known_gas(view)
    if isinstance(here, int):
        b = buildings[here]
        if not b["fire"]:
            if gas == here:
                return ShutGas()
            if b["searched"] and any(v["state"] == "injured" for v in b["victims"] or []):
                return Treat()
            if not b["searched"] and robot_at(view, b, robots) is None:
                return Search()
    target = _destination(view, buildings, gas, robots)
    if target is None or target == here:
        return None
    if human["action"] == "moving" and human["target"] == target:
        return None
    return Move(target)


def _destination(
    view: View, buildings: Mapping[int, Building], gas: int | None, robots: Sequence[str]
) -> int | Literal["shelter"] | None:
    """Where to go: the known leak; injured victims to treat; a building to search that no
    robot is nearer to; the burning leak's entrance; else stay on course (or go to shelter)."""
    human = view["human"]
    hx, hy = human["x"], human["y"]

    def dist(b: Building) -> tuple[float, int]:
        return (math.hypot(b["x"] - hx, b["y"] - hy), b["id"])

    if gas is not None and not buildings[gas]["fire"]:
        return gas
    current = human["target"] if human["action"] == "moving" else None
    treat = [
        b
        for b in buildings.values()
        if not b["fire"] and any(v["state"] == "injured" for v in b["victims"] or [])
    ]
    if treat:
        if current in {b["id"] for b in treat}:
            return current
        return int(min(treat, key=dist)["id"])

    def robot_nearer(b: Building) -> bool:  # division of labour: leave it to the faster robot
        mine = dist(b)[0]
        return any(
            math.hypot(b["x"] - view["positions"][r]["x"], b["y"] - view["positions"][r]["y"])
            < mine
            for r in robots
        )

    search = [
        b
        for b in buildings.values()
        if not b["fire"]
        and not b["searched"]
        and robot_at(view, b, robots) is None
        and not robot_nearer(b)
    ]
    if search:
        if current in {b["id"] for b in search}:
            return current
        return int(min(search, key=dist)["id"])
    if gas is not None:
        return gas  # burning: wait at its entrance for a robot to put the fire out
    if current is not None:
        return current
    return None if human["location"] is not None else SHELTER


class Pace:
    """When the human is ready to act: a reaction time after each arrival or finished sub-task
    (exponential with mean `reaction_time`, drawn from `rng`), and `command_cost` s after each
    command it sends."""

    def __init__(self, rng: np.random.Generator, reaction_time: float, command_cost: float) -> None:
        self.rng = rng
        self.reaction_time = float(reaction_time)
        self.command_cost = float(command_cost)
        self.ready_at = 0.0
        self._last_state: tuple | None = None

    def see(self, human: Mapping[str, Any], t: float) -> None:
        """The view's human at time `t`: becoming idle starts a reaction time."""
        state = (human["action"], human["location"], human["target"])
        if state != self._last_state:
            if human["action"] == "idle" and self._last_state is not None:
                # a sub-task finished or the human arrived: think before the next action
                delay = float(self.rng.exponential(self.reaction_time))
                self.ready_at = max(self.ready_at, t + delay)
            self._last_state = state

    def ready(self, t: float) -> bool:
        return t >= self.ready_at

    def commanded(self, t: float) -> None:
        """A command sent at `t` delays the next action by its cost."""
        self.ready_at = max(self.ready_at, t + self.command_cost)


def idle_robots(
    view: Mapping[str, Any],
    robots: Sequence[str],
    before: Mapping[str, tuple[float, float]],
) -> list[str]:
    """The robots the view shows heading for, or standing at, a building that needs nobody as
    far as it tells; `before`: their positions one view before (missing: standing still)."""
    gas = known_gas(view)
    positions = view["positions"]
    out = []
    for r in robots:
        now = (float(positions[r]["x"]), float(positions[r]["y"]))
        b = heading_for(view["buildings"], now, before.get(r, now))
        if b is not None and needs_nobody(b, gas):
            out.append(r)
    return out


__all__ = [
    "AT",
    "Pace",
    "heading_for",
    "idle_robots",
    "known_gas",
    "needs_nobody",
    "next_action",
    "robot_at",
]
