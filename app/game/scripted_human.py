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
only when `decide` is called once per tick, as headless play does.

An *instruct* sends the robot where the human, without the robots' gas knowledge, believes it
is most needed (see `_most_needed`); an *inquire* is "Status?".

**Latent trust** per robot: a constant, a function of game time, or a piecewise-constant
schedule `[(t0, g0), (t1, g1), ...]` (value `g_i` from time `t_i` on). `trust_at(t)` returns the
trust in force on the tick interval starting at `t`: the trust that generated the commands.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from app.game.inputs import Input, Inquire, Instruct, Move, Search, ShutGas, Treat
from app.game.scenario import SHELTER, child_rng
from app.trust.events import INQUIRE, RelationalEvent
from app.trust.statistics import STATISTIC_NAMES, StatisticsTracker

#: The scripted human's BREM coefficients (names = STATISTIC_NAMES). Trust lowers the rate of
#: both commands (a trusting human checks and overrides less); an answer from the robot lowers
#: the urge to ask again (reciprocity), which keeps the process from exciting itself; recent
#: instructions make more commands likely (command), recent commands to a robot slightly more
#: of the same (inertia). At trust 0.5 and no history the rates are about 0.048 inquiries and
#: 0.030 instructions per second per robot, i.e. some 14 and 9 per robot in a 300 s trial.
DEFAULT_THETA: dict[str, float] = {
    "baseline_inquire": -2.3,
    "baseline_instruct": -2.8,
    "inertia": 0.2,
    "reciprocity": -0.3,
    "command": 0.15,
    "trust": -1.5,
}

TrustSpec = float | Callable[[float], float] | Sequence[tuple[float, float]]


def _trust_function(spec: TrustSpec) -> Callable[[float], float]:
    if callable(spec):
        return spec
    if isinstance(spec, int | float):
        value = float(spec)
        _check_trust(value)
        return lambda _t: value
    steps = sorted((float(t), float(g)) for t, g in spec)
    if not steps:
        raise ValueError("a trust schedule needs at least one (time, trust) pair")
    for _, g in steps:
        _check_trust(g)
    times = [t for t, _ in steps]
    values = [g for _, g in steps]

    def piecewise(t: float) -> float:
        i = 0
        for j, start in enumerate(times):
            if start <= t:
                i = j
        return values[i]

    return piecewise


def _check_trust(value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"trust must be in [0, 1], got {value}")


def theta_vector(theta: Mapping[str, float] | Sequence[float]) -> np.ndarray:
    """`theta` as an array in STATISTIC_NAMES order (a mapping must name every statistic)."""
    if isinstance(theta, Mapping):
        missing = set(STATISTIC_NAMES) - set(theta)
        extra = set(theta) - set(STATISTIC_NAMES)
        if missing or extra:
            raise ValueError(f"theta: missing {sorted(missing)}, unknown {sorted(extra)}")
        return np.array([float(theta[name]) for name in STATISTIC_NAMES])
    vector = np.asarray(theta, dtype=float)
    if vector.shape != (len(STATISTIC_NAMES),):
        raise ValueError(f"theta needs {len(STATISTIC_NAMES)} values, got shape {vector.shape}")
    return vector


class ScriptedHuman:
    """A deterministic (given `seed`) synthetic participant."""

    def __init__(
        self,
        seed: int,
        theta: Mapping[str, float] | Sequence[float] = DEFAULT_THETA,
        trust: TrustSpec | Mapping[str, TrustSpec] = 0.5,
        robots: Sequence[str] = ("R1", "R2"),
        memory: float = 30.0,
    ) -> None:
        self.seed = int(seed)
        self.theta = theta_vector(theta)
        self.robots = tuple(robots)
        if isinstance(trust, Mapping):
            missing = set(self.robots) - set(trust)
            if missing:
                raise ValueError(f"trust is missing robot(s) {sorted(missing)}")
            self._trust = {r: _trust_function(trust[r]) for r in self.robots}
        else:
            self._trust = {r: _trust_function(trust) for r in self.robots}
        self._rng = child_rng(self.seed, 100)
        self.tracker = StatisticsTracker(self.robots, memory=memory)
        self._seen = 0  # messages of the view already fed to the tracker
        self._sent: dict[str, tuple[int, float]] = {}  # robot -> (building, time) last instructed
        self.commands: list[tuple[float, Input]] = []  # (view time decided at, command)

    # -- trust -----------------------------------------------------------------------------
    def trust_at(self, time: float) -> dict[str, float]:
        """The latent trust per robot in force on the tick interval starting at `time`."""
        out = {}
        for robot, f in self._trust.items():
            g = float(f(time))
            _check_trust(g)
            out[robot] = g
        return out

    # -- the decision ------------------------------------------------------------------------
    def decide(self, view: dict[str, Any]) -> list[Input]:
        """The inputs to send for the next tick, from the human view only."""
        if view.get("outcome") is not None:
            return []
        messages = view["messages"]
        for m in messages[self._seen :]:
            self.tracker.add(
                RelationalEvent(m["time"], m["sender"], m["receiver"], m["type"], m["weight"])
            )
        self._seen = len(messages)
        inputs: list[Input] = []
        action = self._act(view)
        if action is not None:
            inputs.append(action)
        command = self._command(view)
        if command is not None:
            inputs.append(command)
        return inputs

    def _command(self, view: dict[str, Any]) -> Input | None:
        t = float(view["time"])
        dt = 1.0 / float(view["tick_rate"])
        rates = self.tracker.rates(self.theta, self.trust_at(t))
        total = float(rates.sum())
        u = self._rng.random()
        if u >= -math.expm1(-dt * total):
            return None
        pick = self._rng.random() * total
        index = int(np.searchsorted(np.cumsum(rates), pick, side="right"))
        _, robot, kind = self.tracker.dyads[min(index, len(rates) - 1)]
        if kind == INQUIRE:
            command: Input = Inquire(robot)
        else:
            building = self._most_needed(view, robot)
            self._sent[robot] = (building, t)
            command = Instruct(robot, building)
        self.commands.append((t, command))
        return command

    # -- beliefs -----------------------------------------------------------------------------
    @staticmethod
    def _gas(view: dict[str, Any]) -> int | None:
        gas = view.get("gas")
        if gas is None or gas.get("shut"):
            return None
        return int(gas["building"])

    def _most_needed(self, view: dict[str, Any], robot: str) -> int:
        """Where the human believes `robot` is most needed, from what the human can see.

        In order: the known (open) gas leak; a burning building (only robots put fires out);
        a building whose treated victims still wait for transport, as far as the human can
        tell (it cannot see a victim being carried); an unsearched building, the one farthest
        from the human (it searches nearby ones itself). Among equals, the one nearest to the
        robot; a building just sent to the other robot (last 20 s) is avoided.
        """
        t = float(view["time"])
        rx, ry = view["positions"][robot]["x"], view["positions"][robot]["y"]
        hx, hy = view["human"]["x"], view["human"]["y"]
        taken = {b for r, (b, when) in self._sent.items() if r != robot and t - when < 20.0}
        buildings = view["buildings"]
        gas = self._gas(view)
        if gas is not None and gas not in taken:
            return gas

        def near_robot(b: dict) -> float:
            return math.hypot(b["x"] - rx, b["y"] - ry)

        burning = [b for b in buildings if b["fire"] and b["id"] not in taken]
        if burning:
            return min(burning, key=lambda b: (near_robot(b), b["id"]))["id"]
        waiting = [
            b
            for b in buildings
            if b["id"] not in taken
            and b["victims"]
            and any(v["state"] == "treated" for v in b["victims"])
        ]
        if waiting:
            return min(waiting, key=lambda b: (near_robot(b), b["id"]))["id"]
        unsearched = [b for b in buildings if not b["searched"] and b["id"] not in taken]
        if unsearched:
            far = max(unsearched, key=lambda b: (math.hypot(b["x"] - hx, b["y"] - hy), -b["id"]))
            return far["id"]
        open_ = [b for b in buildings if b["id"] not in taken] or buildings
        return min(open_, key=lambda b: (near_robot(b), b["id"]))["id"]

    # -- acting ------------------------------------------------------------------------------
    def _act(self, view: dict[str, Any]) -> Input | None:
        human = view["human"]
        if human["action"] not in ("idle", "moving"):
            return None  # busy with a sub-task
        here = human["location"]
        buildings = {b["id"]: b for b in view["buildings"]}
        gas = self._gas(view)
        if isinstance(here, int):
            b = buildings[here]
            if not b["fire"]:
                if gas == here:
                    return ShutGas()
                if b["searched"] and any(v["state"] == "injured" for v in b["victims"]):
                    return Treat()
                if not b["searched"] and not self._robot_at(view, b):
                    return Search()
        target = self._destination(view, buildings, gas)
        if target is None or target == here:
            return None
        if human["action"] == "moving" and human["target"] == target:
            return None
        return Move(target)

    @staticmethod
    def _robot_at(view: dict[str, Any], b: dict) -> bool:
        for robot in view["robots"]:
            p = view["positions"][robot]
            if abs(p["x"] - b["x"]) < 1e-6 and abs(p["y"] - b["y"]) < 1e-6:
                return True
        return False

    def _destination(
        self, view: dict[str, Any], buildings: dict[int, dict], gas: int | None
    ) -> int | str | None:
        human = view["human"]
        hx, hy = human["x"], human["y"]

        def dist(b: dict) -> float:
            return math.hypot(b["x"] - hx, b["y"] - hy)

        if gas is not None and not buildings[gas]["fire"]:
            return gas
        current = human["target"] if human["action"] == "moving" else None
        treat = [
            b
            for b in buildings.values()
            if not b["fire"]
            and b["searched"]
            and any(v["state"] == "injured" for v in b["victims"])
        ]
        if treat:
            if current in {b["id"] for b in treat}:
                return current
            return min(treat, key=lambda b: (dist(b), b["id"]))["id"]
        search = [
            b
            for b in buildings.values()
            if not b["fire"] and not b["searched"] and not self._robot_at(view, b)
        ]
        if search:
            if current in {b["id"] for b in search}:
                return current
            return min(search, key=lambda b: (dist(b), b["id"]))["id"]
        if gas is not None:
            return gas  # burning: wait at its entrance for a robot to put the fire out
        if current is not None:
            return current
        return None if human["location"] is not None else SHELTER


__all__ = ["DEFAULT_THETA", "ScriptedHuman", "TrustSpec", "theta_vector"]
