"""What a synthetic participant sees happen: the trust events in a view (docs/participants.md).

A robot's reply or repair message is an event of its own kind (`REPLY_EVENTS`); a change of the
world between two views that a robot standing there brought about (a fire out, a building
searched, a victim delivered, the gas shut) is a success of that robot.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from app.game.human_play import AT, robot_at

View = Mapping[str, Any]

#: reply type or repair strategy -> trust event kind
REPLY_EVENTS: dict[str, str] = {
    "refuse": "refusal",
    "comply": "comply",
    "report": "report",
    "explanation": "refusal_explained",
    "seek_confirmation": "seek_confirmation",
    "apology": "apology",
    "denial": "denial",
    "convey_uncertainty": "uncertainty",
}


def message_events(message: Mapping[str, Any]) -> list[str]:
    """The trust event kinds a robot's message is, in order (a report with its confidence is
    an uncertainty and a report)."""
    key = message.get("strategy") or message["type"]
    kinds = []
    kind = REPLY_EVENTS.get(key)
    if kind is not None:
        kinds.append(kind)
    if key == "convey_uncertainty":
        kinds.append("report")
    return kinds


def _at(p: Mapping[str, float], b: Mapping[str, Any]) -> bool:
    return abs(p["x"] - b["x"]) < AT and abs(p["y"] - b["y"]) < AT


def successes(prev: View, view: View, robots: Sequence[str]) -> list[str]:
    """The robots credited with a visible success between `prev` and `view`, in order."""
    out = []
    human = view["positions"]["H"]
    old = {b["id"]: b for b in prev["buildings"]}
    for b in view["buildings"]:
        o = old[b["id"]]
        done = (o["fire"] and not b["fire"]) or (
            b["searched"] and not o["searched"] and not _at(human, b)
        )
        if done:
            robot = robot_at(view, b, robots)
            if robot is not None:
                out.append(robot)
    if view["delivered"] > prev["delivered"]:
        shelter = view["shelter"]
        out += [r for r in robots if _at(view["positions"][r], shelter)]
    gas, old_gas = view.get("gas"), prev.get("gas")
    if gas is not None and gas["shut"] and not (old_gas or {}).get("shut"):
        where = next(b for b in view["buildings"] if b["id"] == gas["building"])
        robot = robot_at(view, where, robots)
        if robot is not None and not _at(human, where):
            out.append(robot)
    return out


__all__ = ["REPLY_EVENTS", "message_events", "successes"]
