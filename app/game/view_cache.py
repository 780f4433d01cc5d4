"""The human view kept up to date incrementally, with patches of what changed.

Only what can have moved is recomputed every tick (times, positions, the human's progress);
every other key is recomputed only when what it is a function of (its stamp) has changed, and
its value is shared between views until then, so views handed out are read-only.
"""

from __future__ import annotations

from typing import Any, Protocol

from app.game import rules
from app.game.state import Agent, GameState
from app.game.types import CARRYING, IDLE, MOVING
from app.trust.events import HUMAN


class ViewParts(Protocol):
    """What the cache needs built from scratch (`app.game.views.Views` has it)."""

    def fresh_human_view(self) -> dict: ...

    def buildings(self) -> list[dict]: ...

    def gas(self) -> dict | None: ...

    def activity(self, a: Agent) -> dict: ...


class ViewCache:
    """The human view of `state`, kept up to date from `parts` (only what changed is rebuilt)."""

    def __init__(self, state: GameState, parts: ViewParts) -> None:
        self._state = state
        self._parts = parts
        self._view_agents = [state.human, *state.robot_agents]
        self._buildings_version = -1
        self._buildings_view: list[dict] = []
        self._view: dict | None = None
        self._view_version = 0
        self._view_changed: dict[str, int] = {}  # key -> version at which its value changed
        self._view_last_changes: dict[str, Any] = {}  # the keys changed at _view_version
        self._view_stamps: dict[str, Any] = {}  # key -> what its value was computed from
        self._position_entries: dict[str, tuple[float, float, dict]] = {}  # standing agents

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
        g = self._state
        view = self._view
        if view is None:
            view = self._view = self._parts.fresh_human_view()
            self._view_stamps = self._view_stamps_now()
            self._view_changed = dict.fromkeys(view, 0)
            return view
        st = self._view_stamps
        s = g.settings
        new: dict[str, Any] = {}
        tick = g.tick
        if tick != view["tick"]:
            new["tick"] = tick
            new["time"] = g.time
            new["time_left"] = max(0.0, round(s.time_limit - g.time, 4))
        wv = g.world_version
        if wv != st["buildings"]:
            st["buildings"] = wv
            if self._buildings_version != wv:
                self._buildings_view = self._parts.buildings()
                self._buildings_version = wv
            new["buildings"] = self._buildings_view
        new["delivered"] = g.n_delivered
        gas_key = self._gas_key()
        if gas_key is None or gas_key != st["gas"]:
            st["gas"] = gas_key
            new["gas"] = self._parts.gas()
        pos_key = self._positions_key()
        if pos_key is None or pos_key != st["positions"]:
            st["positions"] = pos_key
            new["positions"] = self._positions_now()
        human_key = self._human_key()
        if human_key is None or human_key != st["human"]:
            st["human"] = human_key
            h = g.human
            here = new.get("positions", view["positions"])[HUMAN]  # its rounded position
            new["human"] = {
                "x": here["x"],
                "y": here["y"],
                "location": h.location,
                **self._parts.activity(h),
            }
        actions_key = rules.actions_key(g)
        if actions_key != st["actions"]:
            st["actions"] = actions_key
            new["actions"] = rules.actions_view(g)
        n = len(g.message_views)
        if n != st["messages"]:
            st["messages"] = n
            new["messages"] = list(g.message_views)  # shared entries: treat as read-only
        if g.last_rejected is not st["last_rejected"]:
            st["last_rejected"] = g.last_rejected
            new["last_rejected"] = g.last_rejected
        if g.outcome is not st["outcome"]:
            st["outcome"] = g.outcome
            new["outcome"] = None if g.outcome is None else g.outcome.to_dict()
        presence = g.presence
        if presence is not st["presence"]:
            st["presence"] = presence
            new["presence"] = presence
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
        g = self._state
        if g.gas_shown():
            return None  # live density, as of now
        return (id(g.gas_known), g.gas_known, g.leak_open)

    def _positions_key(self) -> tuple | None:
        key = []
        for a in self._view_agents:
            if a.activity in (MOVING, CARRYING):
                return None
            key.append(a.x)
            key.append(a.y)
        return tuple(key)

    def _human_key(self) -> tuple | None:
        g = self._state
        h = g.human
        if h.activity != IDLE:
            return None  # moving or in a sub-task: progress and remaining change every tick
        return (h.x, h.y, h.location)

    def _positions_now(self) -> dict:
        """``Views.positions()``, reusing the entries of agents standing where they stood."""
        g = self._state
        k, rate, cache = g.tick, g.tick_rate, self._position_entries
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

    def _view_stamps_now(self) -> dict[str, Any]:
        g = self._state
        return {
            "buildings": g.world_version,
            "gas": self._gas_key(),
            "positions": self._positions_key(),
            "human": self._human_key(),
            "actions": rules.actions_key(g),
            "messages": len(g.message_views),
            "last_rejected": g.last_rejected,
            "outcome": g.outcome,
            "presence": g.presence,
        }


__all__ = ["ViewCache"]
