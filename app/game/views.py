"""What each reader may see: the human view (schema: docs/engine.md "Human view") built from
scratch, and the experimenter's full state. `Views` only reads its `GameState`; `view_cache`
keeps the human view up to date incrementally, with `Views.fresh_human_view` as its reference
(the cache test rebuilds it every tick)."""

from __future__ import annotations

from typing import Any

from app.game import rules
from app.game.rounding import round4
from app.game.state import Agent, GameState
from app.game.types import CARRIED, CARRYING, IDLE, MOVING, TREATED
from app.trust.events import COMMAND_TYPES, HUMAN

#: the human view's schema version
SCHEMA = 1


class Views:
    """The views of one trial's `state`, each built from scratch when asked."""

    def __init__(self, state: GameState) -> None:
        self._state = state

    def gas(self) -> dict | None:
        """The view's ``gas``: what the human knows of the leak (or is shown of it)."""
        g = self._state
        if g.gas_shown():
            return {
                "building": g.gas_building,
                "density": round4(g.density()),
                "as_of": g.time,
                "shut": not g.leak_open,
                "source": "shown",
            }
        if g.gas_known is None:
            return None
        view = dict(g.gas_known)
        view["shut"] = not g.leak_open
        return view

    def activity(self, a: Agent) -> dict:
        """What agent `a` does now: action, target, progress in [0, 1], seconds remaining."""
        g = self._state
        k = g.tick
        if a.activity in (MOVING, CARRYING):
            total = a.due - a.t0
            progress = 1.0 if total <= 0 else (k - a.t0) / total
            return {
                "action": a.activity,
                "target": a.dest,
                "progress": round4(progress),
                "remaining": round4((a.due - k) / g.tick_rate),
            }
        if a.activity in (IDLE,):
            return {"action": IDLE, "target": None, "progress": None, "remaining": None}
        total = a.due - a.work_start
        return {
            "action": a.activity,
            "target": a.work_building,
            "progress": round4((k - a.work_start) / total),
            "remaining": round4((a.due - k) / g.tick_rate),
        }

    def buildings(self) -> list[dict]:
        """The view's ``buildings``: fire, searched, and the victims of a searched building."""
        g = self._state
        buildings = []
        for b in g.scenario.buildings:
            searched = g.searched[b.id]
            victims = None
            if searched:
                victims = [
                    {
                        "id": v,
                        "state": TREATED if g.victim_state[v] == CARRIED else g.victim_state[v],
                    }
                    for v in g.victims_at[b.id]
                ]
            buildings.append(
                {
                    "id": b.id,
                    "x": b.x,
                    "y": b.y,
                    "fire": g.fire[b.id],
                    "searched": searched,
                    "victims": victims,
                }
            )
        return buildings

    def positions(self) -> dict:
        """Every agent's position now, rounded to mm."""
        g = self._state
        positions = {}
        for name in (HUMAN, *g.robots):
            px, py = g.position(name)
            positions[name] = {"x": round(px, 3), "y": round(py, 3)}
        return positions

    def human_agent(self) -> dict:
        """The view's ``human``: where the participant's agent is and what it does."""
        g = self._state
        x, y = g.position(HUMAN)
        return {
            "x": round(x, 3),
            "y": round(y, 3),
            "location": g.human.location,
            **self.activity(g.human),
        }

    def fresh_human_view(self) -> dict:
        """The human view built from scratch, nothing cached (the reference for the cache)."""
        g = self._state
        s = g.settings
        return {
            "schema": SCHEMA,
            "tick": g.tick,
            "time": g.time,
            "time_left": max(0.0, round(s.time_limit - g.time, 4)),
            "time_limit": s.time_limit,
            "tick_rate": s.tick_rate,
            "map_size": s.map_size,
            "building_size": s.building_size,
            "robots": list(g.robots),
            "commands": {kind: getattr(g.wording, kind) for kind in COMMAND_TYPES},
            "shelter": {"x": g.scenario.shelter[0], "y": g.scenario.shelter[1]},
            "buildings": self.buildings(),
            "delivered": g.n_delivered,
            "gas": self.gas(),
            "positions": self.positions(),
            "human": self.human_agent(),
            "actions": rules.actions_view(g),
            "messages": list(g.message_views),
            "last_rejected": g.last_rejected,
            "outcome": None if g.outcome is None else g.outcome.to_dict(),
            "presence": g.presence,
        }

    def full_state(self, human_view: dict) -> dict:
        """Everything, for the experimenter: `human_view` (updated in place and returned) plus
        what only the robots know."""
        g = self._state
        view = human_view
        agents = {}
        for name, a in g.agents.items():
            px, py = g.position(name)
            entry: dict[str, Any] = {
                "x": round(px, 3),
                "y": round(py, 3),
                "location": a.location,
                "carrying": a.victim if a.activity == CARRYING else None,
                **self.activity(a),
            }
            if name != HUMAN:
                entry.update(
                    task=a.task,
                    task_target=a.task_building,
                    held=a.held,
                    autonomy=a.autonomy,
                    repair=sorted(a.repair),
                )
            agents[name] = entry
        view.update(
            seed=g.seed,
            scenario=g.scenario.to_dict(),
            agents=agents,
            victims=[
                {
                    "id": v,
                    "building": g.victim_building[v],
                    "injured": g.victim_injured[v],
                    "state": st,
                }
                for v, st in g.victim_state.items()
            ],
            gas_truth={
                "building": g.gas_building,
                "density": round(g.density(), 4),
                "open": g.leak_open,
                "alarm": g.alarm,
                "assigned": g.gas_robot,
                "explosion_time": g.scenario.explosion_time,
            },
            human_gas=view["gas"],
        )
        return view


__all__ = ["SCHEMA", "Views"]
