"""A scripted participant: plays sensibly and talks to the robots the way the BREM assumes.

`ScriptedHuman.decide(view)` reads only the human view dict (`Game.human_view()`, the same dict
the websocket server sends), so the same class can play headless or over a socket.

**Commands** (SPEC §3). The human keeps its own `app.trust.statistics.StatisticsTracker`, fed
with every relational event of the view's message log in log order, so its statistics are
exactly the ones the trust filter computes from the logged events. At each decision for the
tick interval `(t, t + dt]` (`t` the view's time, `dt = 1 / tick_rate`) it takes the hazards
`lambda_d = exp(theta · S_d)` of the four dyads `(H, r, k)` under the statistics after every
event up to `t` and the latent trust `G(r) = trust_at(t)[r]`, and sends at most one command:
with probability `1 - exp(-dt · sum_d lambda_d)` one command, of dyad `d` with probability
`lambda_d / sum lambda`. The command is applied at the next tick, time `t + dt`, before that
tick's robot replies, so in the log it is scored with exactly the statistics used to sample it
(the tick discretisation is the only approximation of the continuous-time model; it drops a
second command within one tick, a probability of order `(dt · sum lambda)^2 / 2`). This is exact
when `decide` is called once per tick, as headless play does; a view that skipped ticks (a slow
socket) gets the hazard of all the ticks since the last view, the same view twice none.

An *instruct* sends the robot where the human, without the robots' gas knowledge, believes it
is most needed (see `_most_needed`); an *inquire* is "Status?".

**Latent trust** per robot: a constant, a function of game time, a piecewise-constant
schedule `[(t0, g0), (t1, g1), ...]` (value `g_i` from time `t_i` on), a dict of those per robot,
or — the default — `ReactiveTrust`, which falls while the human sees a robot do something that
looks pointless to it (see there). `trust_at(t)` returns the trust in force on the tick interval
starting at `t`, and `trust_log` every value used: the trust that generated the commands.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence
from typing import Any

from app.constants import ROBOTS, SeedStream
from app.game.human_commands import CommandSampler
from app.game.human_play import Pace, heading_for, known_gas, needs_nobody, next_action
from app.game.human_trust import (
    DEFAULT_THETA,
    MODERATE_THETA,
    ReactiveTrust,
    TrustSpec,
    check_trust,
    theta_vector,
    trust_function,
)
from app.game.inputs import Input, answer_presence
from app.game.scenario import child_rng
from app.trust.statistics import StatisticsTracker


class ScriptedHuman:
    """A deterministic (given `seed`) synthetic participant."""

    def __init__(
        self,
        seed: int,
        theta: Mapping[str, float] | Sequence[float] = DEFAULT_THETA,
        trust: TrustSpec | Mapping[str, TrustSpec] | ReactiveTrust | None = None,
        robots: Sequence[str] = ROBOTS,
        memory: float = 30.0,
        reaction_time: float = 4.0,
        command_time: float = 0.5,
    ) -> None:
        self.seed = int(seed)
        self._presence_answered: set[int] = set()  # the attention questions answered
        self.theta = theta_vector(theta)
        self.robots = tuple(robots)
        if trust is None:
            trust = ReactiveTrust()
        self.reactive = trust if isinstance(trust, ReactiveTrust) else None
        self._g = {r: self.reactive.start for r in self.robots} if self.reactive else {}
        self._prev_pos: dict[str, tuple[float, float]] = {}
        #: the trust used for each decision: (view time, {robot: trust}), in time order
        self.trust_log: list[tuple[float, dict[str, float]]] = []
        self._log_times: list[float] = []
        if self.reactive is not None:
            self._trust = {}
        elif isinstance(trust, Mapping):
            missing = set(self.robots) - set(trust)
            if missing:
                raise ValueError(f"trust is missing robot(s) {sorted(missing)}")
            self._trust = {r: trust_function(trust[r]) for r in self.robots}
        else:
            assert not isinstance(trust, ReactiveTrust)  # handled first
            self._trust = {r: trust_function(trust) for r in self.robots}
        self.reaction_time = float(reaction_time)
        self.command_time = float(command_time)
        self.sampler = CommandSampler(
            self.theta, self.robots, child_rng(self.seed, SeedStream.HUMAN_COMMANDS), memory=memory
        )
        self.pace = Pace(
            child_rng(self.seed, SeedStream.HUMAN_PACE), self.reaction_time, self.command_time
        )
        self._last_tick: int | None = None

    @property
    def tracker(self) -> StatisticsTracker:
        """The statistics of the commands so far (the trust filter's class)."""
        return self.sampler.tracker

    @property
    def commands(self) -> list[tuple[float, Input]]:
        """(view time decided at, command) of every command sent."""
        return self.sampler.commands

    # -- trust -----------------------------------------------------------------------------
    def trust_at(self, time: float) -> dict[str, float]:
        """The latent trust per robot in force on the tick interval starting at `time`.

        For reactive trust this is the value the human used at its last decision at or before
        `time` (the start value before the first).
        """
        if self.reactive is not None:
            i = bisect.bisect_right(self._log_times, time) - 1
            if i < 0:
                return {r: self.reactive.start for r in self.robots}
            return dict(self.trust_log[i][1])
        out = {}
        for robot, f in self._trust.items():
            g = float(f(time))
            check_trust(g)
            out[robot] = g
        return out

    # -- the decision ------------------------------------------------------------------------
    def decide(self, view: dict[str, Any]) -> list[Input]:
        """The inputs to send for the next tick, from the human view only."""
        if view.get("outcome") is not None:
            return []
        self.sampler.read(view["messages"])
        t = float(view["time"])
        self.pace.see(view["human"], t)
        inputs: list[Input] = []
        if self.pace.ready(t):
            action = next_action(view, self.robots)
            if action is not None:
                inputs.append(action)
        command = self._command(view)
        if command is not None:
            inputs.append(command)
            self.pace.commanded(t)
        present = answer_presence(view, self._presence_answered)
        if present is not None:
            inputs.append(present)
        return inputs

    def _command(self, view: dict[str, Any]) -> Input | None:
        t = float(view["time"])
        tick = int(view["tick"])
        dt = 1.0 / float(view["tick_rate"])
        if self._last_tick is not None:
            # views that skipped ticks (a slow socket) carry the hazard of the ticks skipped;
            # the same view twice carries none
            dt *= max(0, tick - self._last_tick)
        self._last_tick = tick
        if dt <= 0:
            return None
        if self.reactive is not None:
            self._react(view, dt)
            trust = dict(self._g)
        else:
            trust = self.trust_at(t)
        self.trust_log.append((t, trust))
        self._log_times.append(t)
        return self.sampler.sample(t, dt, trust, lambda robot: self._most_needed(view, robot))

    def _react(self, view: dict[str, Any], dt: float) -> None:
        spec = self.reactive
        assert spec is not None
        for robot in self.robots:
            p = view["positions"][robot]
            pos = (p["x"], p["y"])
            prev = self._prev_pos.get(robot, pos)
            self._prev_pos[robot] = pos
            # looks wrong: heading for, or standing at, a building that needs nobody
            b = heading_for(view["buildings"], pos, prev)
            wrong = b is not None and needs_nobody(b)
            target, tau = (spec.low, spec.tau_drop) if wrong else (spec.high, spec.tau_recover)
            g = self._g[robot]
            self._g[robot] = min(1.0, max(0.0, g + (target - g) * -math.expm1(-dt / tau)))

    # -- beliefs -----------------------------------------------------------------------------
    def _most_needed(self, view: dict[str, Any], robot: str) -> int:
        """Where the human believes `robot` is most needed, from what the human can see.

        In order: the known (open) gas leak; a burning building (only robots put fires out);
        a building whose treated victims still wait for transport, as far as the human can
        tell (it cannot see a victim being carried); "come with me": the building the human
        works at or heads for; a building with injured victims (to be there when they are
        treated); else the building nearest to the human. Among equals, the one nearest to the
        robot; a building just sent to the other robot (last 20 s) is avoided. Without the gas
        information this is often wrong.
        """
        t = float(view["time"])
        rx, ry = view["positions"][robot]["x"], view["positions"][robot]["y"]
        hx, hy = view["human"]["x"], view["human"]["y"]
        taken = self.sampler.taken(robot, t)
        buildings = view["buildings"]
        gas = known_gas(view)
        if gas is not None and gas not in taken:
            return gas

        def near_robot(b: dict) -> float:
            return math.hypot(b["x"] - rx, b["y"] - ry)

        burning = [b for b in buildings if b["fire"] and b["id"] not in taken]
        if burning:
            return min(burning, key=lambda b: (near_robot(b), b["id"]))["id"]

        def waiting(state: str) -> list[dict]:
            return [
                b
                for b in buildings
                if b["id"] not in taken
                and b["victims"]
                and any(v["state"] == state for v in b["victims"])
            ]

        candidates = waiting("treated")  # victims to carry, as far as the human can tell
        if candidates:
            return min(candidates, key=lambda b: (near_robot(b), b["id"]))["id"]
        # "come with me": where the human works or heads, to carry the victims it will treat
        mine = view["human"]["target"] if view["human"]["action"] != "idle" else None
        if mine is None and isinstance(view["human"]["location"], int):
            mine = view["human"]["location"]
        if isinstance(mine, int) and mine not in taken:
            return mine
        candidates = waiting("injured")
        if candidates:
            return min(candidates, key=lambda b: (near_robot(b), b["id"]))["id"]
        # nothing visibly needs a robot: "come to me", the building nearest to the human
        open_ = [b for b in buildings if b["id"] not in taken] or buildings
        return min(open_, key=lambda b: (math.hypot(b["x"] - hx, b["y"] - hy), b["id"]))["id"]


__all__ = [
    "DEFAULT_THETA",
    "MODERATE_THETA",
    "ReactiveTrust",
    "ScriptedHuman",
    "TrustSpec",
    "theta_vector",
]
