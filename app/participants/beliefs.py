"""What a synthetic participant believes from its view: where a robot is needed, and which
robots look pointless. Without the robots' gas knowledge both are often wrong, which is the
paper's mechanism of distrust (docs/participants.md, "Knowledge")."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from app.game.human_play import idle_robots, known_gas

View = Mapping[str, Any]
Positions = dict[str, tuple[float, float]]


def pointless(view: View, robots: Sequence[str], before: Positions) -> tuple[list[str], Positions]:
    """Robots heading for, or standing at, a building that needs nobody (as the participant
    can tell, the gas leak it knows of excepted); `before`: their positions one view before.
    Returns them and the positions now."""
    positions = view["positions"]
    now = {r: (positions[r]["x"], positions[r]["y"]) for r in robots}
    return idle_robots(view, robots, before), now


def most_needed(view: View, robot: str, taken: set[int]) -> int:
    """Where the participant believes `robot` is needed, from what the view shows.

    The known open gas leak; else a burning building (only robots put fires out); else a
    building whose victims wait for transport as far as it can tell; else where the
    participant works (to carry what it treats); else an unsearched building; else the
    building nearest to it. A building in `taken` (just sent to the other robot) is avoided.
    """
    p = view["positions"][robot]
    hx, hy = view["human"]["x"], view["human"]["y"]
    buildings = [b for b in view["buildings"] if b["id"] not in taken] or view["buildings"]
    gas = known_gas(view)
    if gas is not None and gas not in taken:
        return gas

    def near(b: Mapping[str, Any]) -> tuple[float, int]:
        return (math.hypot(b["x"] - p["x"], b["y"] - p["y"]), b["id"])

    def with_state(state: str) -> list[Mapping[str, Any]]:
        return [b for b in buildings if any(v["state"] == state for v in b["victims"] or [])]

    for group in ([b for b in buildings if b["fire"]], with_state("treated")):
        if group:
            return int(min(group, key=near)["id"])
    human = view["human"]
    mine = human["target"] if human["action"] != "idle" else human["location"]
    if isinstance(mine, int) and mine not in taken:
        return mine
    for group in (with_state("injured"), [b for b in buildings if not b["searched"]]):
        if group:
            return int(min(group, key=near)["id"])
    return int(min(buildings, key=lambda b: (math.hypot(b["x"] - hx, b["y"] - hy), b["id"]))["id"])


__all__ = ["most_needed", "pointless"]
