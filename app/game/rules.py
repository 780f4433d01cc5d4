"""What the human may do now, and why not.

One set of checks serves both the engine, which rejects an input with the reason given here,
and the human view's ``actions``, which tell the page what it can offer: a control the page
disables is exactly an input the engine would reject, with the same words. The reasons are
English (in the game log too); each is made from a catalog template (`app.i18n.Message`), by
which the game page shows it in the study's language (static/js/i18n.js). The checks read
only what the human may know (a leak it has not learned of is not one it can shut).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from app.game.scenario import SHELTER
from app.game.types import IDLE, INJURED, MOVING, SEARCH, SHUT
from app.i18n import N_, Message
from app.trust.events import COMMAND_TYPES

if TYPE_CHECKING:
    from app.game.state import GameState

TRIAL_OVER = N_("The trial is over.")
#: the words for what the human is busy with ("You are busy (treat).")
BUSY_WITH = {"search": N_("search"), "treat": N_("treat"), "shut_gas": N_("shut gas")}
#: the sub-tasks a human input can ask for, by input kind
SUBTASKS = ("search", "treat", "shut_gas")


def busy_reason(g: GameState) -> str | None:
    h = g.human
    if h.activity in (IDLE, MOVING):
        return None
    activity = BUSY_WITH.get(h.activity, h.activity.replace("_", " "))
    return Message("You are busy ({activity}).", activity=activity)


def move_reason(g: GameState, target: Any) -> str | None:
    """Why the human cannot walk to ``target`` now (None: it can; a move to where it is
    already going is accepted and changes nothing)."""
    if target != SHELTER and not (isinstance(target, int) and 1 <= target <= g.n_buildings):
        return Message("There is no building {building}.", building=target)
    busy = busy_reason(g)
    if busy is not None:
        return busy
    if g.human.location == target:
        return Message("You are already at {place}.", place=_place(target))
    return None


def _place(target: Any) -> str:
    """ "the shelter" or "Building N", as a text the page can show in its language."""
    return (
        N_("the shelter") if target == SHELTER else Message("Building {building}", building=target)
    )


def waiting_victim(g: GameState, b: int) -> int | None:
    """The first injured victim in building ``b`` nobody is treating yet."""
    for v in g.victims_at[b]:
        if g.victim_state[v] == INJURED and v not in g.treating:
            return v
    return None


def knows_gas(g: GameState, shown: bool | None = None) -> bool:
    """Whether the human knows where the leak is (learnt, or shown by a robot); ``shown`` is
    ``g.gas_shown()`` when the caller has it already."""
    return g.gas_known is not None or (g.gas_shown() if shown is None else shown)


def subtask_reason(g: GameState, kind: str) -> str | None:
    """Why the human cannot start sub-task ``kind`` (an input kind) where it is now."""
    if kind == "extinguish":
        return N_("Only robots can put out fires.")
    if kind == "carry":
        return N_("Only robots can carry victims to the shelter.")
    busy = busy_reason(g)
    if busy is not None:
        return busy
    h = g.human
    b = h.location
    if not isinstance(b, int):
        where = N_("on the way") if h.activity == MOVING else N_("at the shelter")
        return Message("You must be at a building to do that (you are {where}).", where=where)
    if g.fire[b]:
        return Message("The entrance of Building {building} is blocked by fire.", building=b)
    if kind == "search":
        if g.searched[b]:
            return Message("Building {building} has already been searched.", building=b)
        if (SEARCH, b) in g.busy:
            return Message("Building {building} is already being searched.", building=b)
        return None
    if kind == "treat":
        if not g.searched[b]:
            return Message("Building {building} has not been searched yet.", building=b)
        if waiting_victim(g, b) is None:
            return Message(
                "There is no injured victim to treat in Building {building}.", building=b
            )
        return None
    if kind == "shut_gas":
        if not knows_gas(g):
            return Message("You know of no gas leak in Building {building}.", building=b)
        if b != g.gas_building:
            return Message("There is no gas leak in Building {building}.", building=b)
        if not g.leak_open:
            return N_("The gas leak is already shut down.")
        if (SHUT, b) in g.busy:
            return N_("The gas leak is already being shut down.")
        return None
    raise ValueError(f"not a sub-task input: {kind!r}")


def _entry(reason: str | None) -> dict[str, Any]:
    return {"ok": reason is None, "reason": reason}


def actions_view(g: GameState) -> dict[str, Any]:
    """The view's ``actions``: each thing the human can ask for now, ok or why not."""
    if g.outcome is not None:
        over = _entry(TRIAL_OVER)
        moves = [{"target": t, **over} for t in (SHELTER, *range(1, g.n_buildings + 1))]
        return {"move": moves, **dict.fromkeys((*SUBTASKS, *COMMAND_TYPES), over)}
    moves = [
        {"target": t, **_entry(move_reason(g, t))} for t in (SHELTER, *range(1, g.n_buildings + 1))
    ]
    view: dict[str, Any] = {"move": moves}
    for kind in SUBTASKS:
        view[kind] = _entry(subtask_reason(g, kind))
    # commands are always allowed while the trial runs (the robot decides what to do with them)
    for kind in COMMAND_TYPES:
        view[kind] = _entry(None)
    return view


def actions_key(g: GameState, gas_shown: bool | None = None) -> tuple:
    """What :func:`actions_view` is a function of (for the view cache, which passes
    ``g.gas_shown()`` when it has it)."""
    h = g.human
    return (
        g.world_version,
        h.activity,
        h.location,
        tuple(g.busy),
        knows_gas(g, gas_shown),
        g.leak_open,
        g.outcome is None,
    )


__all__ = [
    "SUBTASKS",
    "TRIAL_OVER",
    "actions_key",
    "actions_view",
    "busy_reason",
    "knows_gas",
    "move_reason",
    "subtask_reason",
    "waiting_victim",
]
