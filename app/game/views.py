"""What each reader may see: the human view (schema: docs/engine.md "Human view"), built from
scratch here, and the experimenter's full state. `view_cache` keeps the human view up to date
incrementally; `_human_view_full` is its reference (the cache test rebuilds it every tick)."""

from __future__ import annotations

from typing import Any

from app.game import rules
from app.game.state import Agent, GameState
from app.game.types import CARRIED, CARRYING, IDLE, MOVING, TREATED
from app.trust.events import COMMAND_TYPES, HUMAN

#: the human view's schema version
SCHEMA = 1


class Views(GameState):
    def _gas_view(self) -> dict | None:
        if self.gas_shown():
            return {
                "building": self.gas_building,
                "density": round(self.density(), 4),
                "as_of": self.time,
                "shut": not self.leak_open,
                "source": "shown",
            }
        if self.gas_known is None:
            return None
        view = dict(self.gas_known)
        view["shut"] = not self.leak_open
        return view

    def _activity_view(self, a: Agent) -> dict:
        k = self.tick
        if a.activity in (MOVING, CARRYING):
            total = a.due - a.t0
            progress = 1.0 if total <= 0 else (k - a.t0) / total
            return {
                "action": a.activity,
                "target": a.dest,
                "progress": round(progress, 4),
                "remaining": round((a.due - k) / self._rate, 4),
            }
        if a.activity in (IDLE,):
            return {"action": IDLE, "target": None, "progress": None, "remaining": None}
        total = a.due - a.work_start
        return {
            "action": a.activity,
            "target": a.work_building,
            "progress": round((k - a.work_start) / total, 4),
            "remaining": round((a.due - k) / self._rate, 4),
        }

    def _build_buildings_view(self) -> list[dict]:
        buildings = []
        for b in self.scenario.buildings:
            searched = self.searched[b.id]
            victims = None
            if searched:
                victims = [
                    {
                        "id": v,
                        "state": TREATED
                        if self.victim_state[v] == CARRIED
                        else self.victim_state[v],
                    }
                    for v in self.victims_at[b.id]
                ]
            buildings.append(
                {
                    "id": b.id,
                    "x": b.x,
                    "y": b.y,
                    "fire": self.fire[b.id],
                    "searched": searched,
                    "victims": victims,
                }
            )
        return buildings

    def _positions_view(self) -> dict:
        positions = {}
        for name in (HUMAN, *self.robots):
            px, py = self.position(name)
            positions[name] = {"x": round(px, 3), "y": round(py, 3)}
        return positions

    def _human_agent_view(self) -> dict:
        h = self.human
        x, y = self.position(HUMAN)
        return {
            "x": round(x, 3),
            "y": round(y, 3),
            "location": h.location,
            **self._activity_view(h),
        }

    def _human_view_full(self) -> dict:
        """The human view built from scratch, nothing cached (the reference for the cache)."""
        s = self.settings
        return {
            "schema": SCHEMA,
            "tick": self.tick,
            "time": self.time,
            "time_left": max(0.0, round(s.time_limit - self.time, 4)),
            "time_limit": s.time_limit,
            "tick_rate": s.tick_rate,
            "map_size": s.map_size,
            "building_size": s.building_size,
            "robots": list(self.robots),
            "commands": {kind: getattr(self.wording, kind) for kind in COMMAND_TYPES},
            "shelter": {"x": self.scenario.shelter[0], "y": self.scenario.shelter[1]},
            "buildings": self._build_buildings_view(),
            "delivered": self.n_delivered,
            "gas": self._gas_view(),
            "positions": self._positions_view(),
            "human": self._human_agent_view(),
            "actions": rules.actions_view(self),
            "messages": list(self._message_views),
            "last_rejected": self.last_rejected,
            "outcome": None if self.outcome is None else self.outcome.to_dict(),
            "presence": getattr(self, "presence", None),
        }

    def human_view(self) -> dict:
        raise NotImplementedError  # the cached view (view_cache)

    def full_state(self) -> dict:
        """Everything, for the experimenter: the human view plus what only robots know."""
        view = self.human_view()
        agents = {}
        for name, a in self.agents.items():
            px, py = self.position(name)
            entry: dict[str, Any] = {
                "x": round(px, 3),
                "y": round(py, 3),
                "location": a.location,
                "carrying": a.victim if a.activity == CARRYING else None,
                **self._activity_view(a),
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
            seed=self.seed,
            scenario=self.scenario.to_dict(),
            agents=agents,
            victims=[
                {
                    "id": v,
                    "building": self.victim_building[v],
                    "injured": self.victim_injured[v],
                    "state": st,
                }
                for v, st in self.victim_state.items()
            ],
            gas_truth={
                "building": self.gas_building,
                "density": round(self.density(), 4),
                "open": self.leak_open,
                "alarm": self.alarm,
                "assigned": self.gas_robot,
                "explosion_time": self.scenario.explosion_time,
            },
            human_gas=view["gas"],
        )
        return view


__all__ = ["SCHEMA", "Views"]
