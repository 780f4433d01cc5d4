"""The human view kept up to date incrementally, with patches of what changed.

Only what can have moved is recomputed every tick (times, positions, the human's progress);
every other key is recomputed only when what it is a function of (its stamp) has changed, and
its value is shared between views until then, so views handed out are read-only.
"""

from __future__ import annotations

from typing import Any, Protocol

from app.game import rules
from app.game.rounding import round3, round4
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
        """Bring the cached view up to date; stamp each key whose value changed.

        Each key is compared with its value in the view as it is computed, in the view's key
        order, so the changes (and the patch) list the keys in the same order every time.
        """
        g = self._state
        view = self._view
        if view is None:
            view = self._view = self._parts.fresh_human_view()
            self._view_stamps = self._view_stamps_now()
            self._view_changed = dict.fromkeys(view, 0)
            return view
        st = self._view_stamps
        changes: dict[str, Any] = {}
        tick = g.tick
        if tick != view["tick"]:
            changes["tick"] = tick
            t = tick / g.tick_rate  # g.time
            if t != view["time"]:
                changes["time"] = t
            left = round4(g.settings.time_limit - t)  # round(..., 4)
            left = left if left > 0.0 else 0.0  # max(0.0, left)
            if left != view["time_left"]:
                changes["time_left"] = left
        wv = g.world_version
        if wv != st["buildings"]:
            st["buildings"] = wv
            if self._buildings_version != wv:
                self._buildings_view = self._parts.buildings()
                self._buildings_version = wv
            if self._buildings_view != view["buildings"]:
                changes["buildings"] = self._buildings_view
        if g.n_delivered != view["delivered"]:
            changes["delivered"] = g.n_delivered
        shown = g.gas_shown()
        gas_key = None if shown else (id(g.gas_known), g.gas_known, g.leak_open)  # _gas_key
        if gas_key is None or gas_key != st["gas"]:
            st["gas"] = gas_key
            gas = self._parts.gas()
            if gas != view["gas"]:
                changes["gas"] = gas
        positions = self._positions_now(view["positions"])
        if positions is not None:
            changes["positions"] = positions
        else:
            positions = view["positions"]
        h = g.human
        human_key = None if h.activity != IDLE else (h.x, h.y, h.location)  # _human_key
        if human_key is None or human_key != st["human"]:
            st["human"] = human_key
            here = positions[HUMAN]  # its rounded position
            human = {
                "x": here["x"],
                "y": here["y"],
                "location": h.location,
                **self._parts.activity(h),
            }
            if human != view["human"]:
                changes["human"] = human
        actions_key = rules.actions_key(g, shown)
        if actions_key != st["actions"]:
            st["actions"] = actions_key
            actions = rules.actions_view(g)
            if actions != view["actions"]:
                changes["actions"] = actions
        n = len(g.message_views)
        if n != st["messages"]:
            st["messages"] = n
            messages = list(g.message_views)  # shared entries: treat as read-only
            if messages != view["messages"]:
                changes["messages"] = messages
        if g.last_rejected is not st["last_rejected"]:
            st["last_rejected"] = g.last_rejected
            if g.last_rejected != view["last_rejected"]:
                changes["last_rejected"] = g.last_rejected
        if g.outcome is not st["outcome"]:
            st["outcome"] = g.outcome
            outcome = None if g.outcome is None else g.outcome.to_dict()
            if outcome != view["outcome"]:
                changes["outcome"] = outcome
        presence = g.presence
        if presence is not st["presence"]:
            st["presence"] = presence
            if presence != view["presence"]:
                changes["presence"] = presence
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
    def _gas_key(self, shown: bool) -> tuple | None:
        g = self._state
        if shown:  # g.gas_shown()
            return None  # live density, as of now
        return (id(g.gas_known), g.gas_known, g.leak_open)

    def _human_key(self) -> tuple | None:
        g = self._state
        h = g.human
        if h.activity != IDLE:
            return None  # moving or in a sub-task: progress and remaining change every tick
        return (h.x, h.y, h.location)

    def _positions_now(self, shown: dict) -> dict | None:
        """``Views.positions()`` if it differs from ``shown`` (else None), reusing the entries
        of agents whose rounded position is the one shown, and of agents standing where they
        stood."""
        g = self._state
        k, rate, cache = g.tick, g.tick_rate, self._position_entries
        positions = {}
        changed = False
        for a in self._view_agents:
            name = a.name
            old = shown[name]
            if a.activity in (MOVING, CARRYING):  # the arithmetic of position()
                d = a.speed * (k - a.t0) / rate
                dist = a.dist
                if dist < d:  # min(d, a.dist)
                    d = dist
                x, y = round3(a.x + a.ux * d), round3(a.y + a.uy * d)  # round(..., 3)
                if x == old["x"] and y == old["y"]:
                    positions[name] = old
                else:
                    positions[name] = {"x": x, "y": y}
                    changed = True
            else:
                c = cache.get(name)
                if c is None or c[0] != a.x or c[1] != a.y:
                    c = cache[name] = (a.x, a.y, {"x": round(a.x, 3), "y": round(a.y, 3)})
                entry = positions[name] = c[2]
                if entry is not old and (entry["x"] != old["x"] or entry["y"] != old["y"]):
                    changed = True
        return positions if changed else None

    def _view_stamps_now(self) -> dict[str, Any]:
        g = self._state
        return {
            "buildings": g.world_version,
            "gas": self._gas_key(g.gas_shown()),
            "human": self._human_key(),
            "actions": rules.actions_key(g),
            "messages": len(g.message_views),
            "last_rejected": g.last_rejected,
            "outcome": g.outcome,
            "presence": g.presence,
        }


__all__ = ["ViewCache"]
