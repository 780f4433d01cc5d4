"""One trial played by a synthetic participant: `TrialPlayer.decide(view) -> inputs`.

The player reads only the human view (`Game.human_view()`, the dict the websocket server
sends), once per tick, and returns what to send for the next tick. Per view it:

1. feeds the new messages to its `StatisticsTracker` (the filter's statistics) and turns the
   robots' replies into trust events (a refusal, an explained refusal, a request to confirm, a
   compliance, a report, an apology, a denial);
2. compares the world with the last view for what it can see robots achieve (a fire out, a
   building searched, a victim delivered, the gas shut) — a success of the robot standing there;
   at a failed outcome, a failure for both robots and, for a robot that was following one of
   its instructions (within `blame_window`), an obeyed instruction gone wrong;
3. lets the trust relax toward the set point, draining it for robots that look pointless;
4. maybe sends one command: the BREM hazard `lambda_d = exp(theta . S_d + offset)` with the
   latent trust as the `trust` statistic, never within `min_gap` of its last command and never
   more than `max_per_trial`; an instruction sends the robot where the participant believes it
   is needed, which, without the robots' gas knowledge, is often wrong;
5. maybe acts itself (move, search, treat, shut the gas it knows of) after a reaction time.

Knowledge is the view's: the gas leak is used only once the view shows it (`view["gas"]`).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from app.constants import ROBOTS
from app.game.inputs import Input, Inquire, Instruct, Move, Search, ShutGas, Treat
from app.participants.settings import ParticipantSettings
from app.participants.traits import Traits
from app.participants.trust import LatentTrust
from app.trust.events import INQUIRE, RelationalEvent
from app.trust.statistics import STATISTIC_NAMES, StatisticsTracker

SHELTER = "shelter"
_EPS = 1e-6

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


def _at(p: dict[str, float], b: dict[str, Any]) -> bool:
    return abs(p["x"] - b["x"]) < _EPS and abs(p["y"] - b["y"]) < _EPS


def _needs_nobody(b: dict[str, Any], known_gas: int | None) -> bool:
    """Whether building `b` needs nobody, as far as the participant can tell."""
    if known_gas == b["id"]:
        return False
    return (
        b["searched"]
        and not b["fire"]
        and not any(v["state"] in ("injured", "treated") for v in b["victims"] or [])
    )


class TrialPlayer:
    """A synthetic participant's play of one trial (deterministic given its seed)."""

    def __init__(
        self,
        settings: ParticipantSettings,
        traits: Traits,
        trust: LatentTrust,
        rng: np.random.Generator,
        robots: Sequence[str] = ROBOTS,
        memory: float = 30.0,
        condition: str | None = None,
    ) -> None:
        self.settings = settings
        self.condition = condition  # None: a practice trial
        self.traits = traits
        self.trust = trust
        self.rng = rng
        self.robots = tuple(robots)
        theta = settings.commands.theta
        self.theta = np.array([theta[n] for n in STATISTIC_NAMES])
        self.tracker = StatisticsTracker(self.robots, memory=memory)
        self._seen = 0
        self._last_tick: int | None = None
        self._prev: dict[str, Any] | None = None
        self._last_command = -math.inf
        self._ready_at = 0.0
        self._last_state: tuple | None = None
        self._sent: dict[str, tuple[int, float]] = {}  # robot -> (building, time) instructed
        self._followed: dict[str, float] = {}  # robot -> time it last accepted an instruction
        self._shown = False
        self._positions: dict[str, tuple[float, float]] = {}
        self._dt = 0.1
        self.finished = False
        #: (view time, {robot: trust}) for every tick interval the player decided on
        self.trust_log: list[tuple[float, dict[str, float]]] = []
        self.commands: list[tuple[float, Input]] = []
        self.events: list[tuple[float, str, str]] = []  # (time, robot, trust event kind)
        self.outcome: dict[str, Any] | None = None

    # -- the decision ----------------------------------------------------------------------------
    def decide(self, view: dict[str, Any]) -> list[Input]:
        """The inputs for the next tick, from this view alone."""
        if self.finished:
            return []
        t = float(view["time"])
        tick = int(view["tick"])
        rate = float(view["tick_rate"])
        self._dt = 1.0 / rate
        dt = 1.0 / rate if self._last_tick is None else (tick - self._last_tick) / rate
        if self._last_tick is not None and tick == self._last_tick:
            return []  # the same view again: nothing new to react to
        self._last_tick = tick
        self._read_messages(view, t)
        self._observe_world(view, t)
        self._prev = view
        if view.get("outcome") is not None:
            self._finish(view, t)
            return []
        self.trust.relax(dt, self._pointless(view))
        trust = self.trust.snapshot()
        self.trust_log.append((t, trust))
        inputs: list[Input] = []
        human = view["human"]
        state = (human["action"], human["location"], human["target"])
        if state != self._last_state:
            if human["action"] == "idle" and self._last_state is not None:
                mean = self.settings.actions.reaction_time * self.traits.reaction
                self._ready_at = max(self._ready_at, t + float(self.rng.exponential(mean)))
            self._last_state = state
        if t >= self._ready_at:
            action = self._act(view)
            if action is not None:
                inputs.append(action)
        command = self._command(view, t, dt, trust)
        if command is not None:
            inputs.append(command)
            self._ready_at = max(self._ready_at, t + self.settings.actions.command_cost)
        return inputs

    # -- what it sees --------------------------------------------------------------------------
    def _event(self, t: float, robot: str, kind: str) -> None:
        self.trust.event(robot, kind)
        self.events.append((t, robot, kind))

    def _read_messages(self, view: dict[str, Any], t: float) -> None:
        messages = view["messages"]
        for m in messages[self._seen :]:
            self.tracker.add(
                RelationalEvent(m["time"], m["sender"], m["receiver"], m["type"], m["weight"])
            )
            robot = m["sender"]
            if robot not in self.robots:
                continue
            key = m.get("strategy") or m["type"]
            kind = REPLY_EVENTS.get(key)
            if kind is not None:
                self._event(m["time"], robot, kind)
            if m["type"] == "comply":
                self._followed[robot] = float(m["time"])
            if key == "convey_uncertainty":
                self._event(m["time"], robot, "report")
        self._seen = len(messages)

    def _robot_at(self, view: dict[str, Any], b: dict[str, Any]) -> str | None:
        for r in self.robots:
            if _at(view["positions"][r], b):
                return r
        return None

    def _observe_world(self, view: dict[str, Any], t: float) -> None:
        prev = self._prev
        gas = view.get("gas")
        if gas is not None and gas.get("source") == "shown" and not self._shown:
            self._shown = True
            for r in self.robots:
                self._event(t, r, "shown_state")
        if prev is None:
            return
        human = view["positions"]["H"]
        old = {b["id"]: b for b in prev["buildings"]}
        for b in view["buildings"]:
            o = old[b["id"]]
            done = (o["fire"] and not b["fire"]) or (
                b["searched"] and not o["searched"] and not _at(human, b)
            )
            if done:
                robot = self._robot_at(view, b)
                if robot is not None:
                    self._event(t, robot, "success")
        if view["delivered"] > prev["delivered"]:
            shelter = view["shelter"]
            for r in self.robots:
                if _at(view["positions"][r], shelter):
                    self._event(t, r, "success")
        old_gas = prev.get("gas")
        if gas is not None and gas["shut"] and not (old_gas or {}).get("shut"):
            where = next(b for b in view["buildings"] if b["id"] == gas["building"])
            robot = self._robot_at(view, where)
            if robot is not None and not _at(human, where):
                self._event(t, robot, "success")

    def _finish(self, view: dict[str, Any], t: float) -> None:
        self.finished = True
        self.outcome = dict(view["outcome"])
        if self.outcome.get("result") == "success":
            return
        window = self.settings.trust.blame_window
        for r in self.robots:
            self._event(t, r, "failure")
            if t - self._followed.get(r, -math.inf) <= window:
                self._event(t, r, "obeyed_wrong")

    # -- beliefs ------------------------------------------------------------------------------
    @staticmethod
    def _known_gas(view: dict[str, Any]) -> int | None:
        gas = view.get("gas")
        if gas is None or gas.get("shut"):
            return None
        return int(gas["building"])

    def _pointless(self, view: dict[str, Any]) -> list[str]:
        """Robots heading for, or standing at, a building that needs nobody (as it can tell)."""
        out = []
        prev = self._positions
        gas = self._known_gas(view)
        buildings = view["buildings"]
        positions = view["positions"]
        now = {r: (positions[r]["x"], positions[r]["y"]) for r in self.robots}
        for r in self.robots:
            x, y = now[r]
            px, py = prev.get(r, (x, y))
            dx, dy = x - px, y - py
            step = math.hypot(dx, dy)
            for b in buildings:
                bx, by = b["x"] - x, b["y"] - y
                if step < 1e-9:
                    if abs(bx) < _EPS and abs(by) < _EPS:
                        if _needs_nobody(b, gas):
                            out.append(r)
                        break
                    continue
                along = (bx * dx + by * dy) / step
                if along > 0 and abs(bx * dy - by * dx) / step < 0.5:
                    if _needs_nobody(b, gas):
                        out.append(r)
                    break
        self._positions = now
        return out

    def _most_needed(self, view: dict[str, Any], robot: str) -> int:
        """Where the participant believes `robot` is needed, from what the view shows.

        The known open gas leak; else a burning building (only robots put fires out); else a
        building whose victims wait for transport as far as it can tell; else where the
        participant works (to carry what it treats); else an unsearched building; else the
        building nearest to it. A building sent to the other robot in the last 20 s is avoided.
        """
        t = float(view["time"])
        p = view["positions"][robot]
        hx, hy = view["human"]["x"], view["human"]["y"]
        taken = {b for r, (b, when) in self._sent.items() if r != robot and t - when < 20.0}
        buildings = [b for b in view["buildings"] if b["id"] not in taken] or view["buildings"]
        gas = self._known_gas(view)
        if gas is not None and gas not in taken:
            return gas

        def near(b: dict[str, Any]) -> tuple[float, int]:
            return (math.hypot(b["x"] - p["x"], b["y"] - p["y"]), b["id"])

        def with_state(state: str) -> list[dict[str, Any]]:
            return [b for b in buildings if any(v["state"] == state for v in b["victims"] or [])]

        for group in (
            [b for b in buildings if b["fire"]],
            with_state("treated"),
        ):
            if group:
                return int(min(group, key=near)["id"])
        human = view["human"]
        mine = human["target"] if human["action"] != "idle" else human["location"]
        if isinstance(mine, int) and mine not in taken:
            return mine
        for group in (with_state("injured"), [b for b in buildings if not b["searched"]]):
            if group:
                return int(min(group, key=near)["id"])
        return int(
            min(buildings, key=lambda b: (math.hypot(b["x"] - hx, b["y"] - hy), b["id"]))["id"]
        )

    # -- commands -----------------------------------------------------------------------------
    def _command(
        self, view: dict[str, Any], t: float, dt: float, trust: dict[str, float]
    ) -> Input | None:
        c = self.settings.commands
        if len(self.commands) >= c.max_per_trial:
            return None
        # the hazard of the interval (t, t + dt]; a command may come only min_gap after the last
        if t + dt < self._last_command + c.min_gap - 1e-9:
            return None
        rates = self.tracker.rates(self.theta, trust) * math.exp(self.traits.rate_offset)
        total = float(rates.sum())
        if self.rng.random() >= -math.expm1(-dt * total):
            return None
        pick = self.rng.random() * total
        index = min(int(np.searchsorted(np.cumsum(rates), pick, side="right")), len(rates) - 1)
        _, robot, kind = self.tracker.dyads[index]
        if kind == INQUIRE:
            command: Input = Inquire(robot)
        else:
            building = self._most_needed(view, robot)
            self._sent[robot] = (building, t)
            command = Instruct(robot, building)
        self._last_command = t + dt  # it applies at the next tick
        self.commands.append((t, command))
        return command

    # -- its own play ----------------------------------------------------------------------------
    def _act(self, view: dict[str, Any]) -> Input | None:
        human = view["human"]
        if human["action"] not in ("idle", "moving"):
            return None  # busy with a sub-task
        here = human["location"]
        buildings = {b["id"]: b for b in view["buildings"]}
        gas = self._known_gas(view)
        if isinstance(here, int):
            b = buildings[here]
            if not b["fire"]:
                if gas == here:
                    return ShutGas()
                if b["searched"] and any(v["state"] == "injured" for v in b["victims"] or []):
                    return Treat()
                if not b["searched"] and self._robot_at(view, b) is None:
                    return Search()
        target = self._destination(view, buildings, gas)
        if target is None or target == here:
            return None
        if human["action"] == "moving" and human["target"] == target:
            return None
        return Move(target)

    def _destination(
        self, view: dict[str, Any], buildings: dict[int, dict[str, Any]], gas: int | None
    ) -> int | str | None:
        human = view["human"]
        hx, hy = human["x"], human["y"]

        def dist(b: dict[str, Any]) -> tuple[float, int]:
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

        def robot_nearer(b: dict[str, Any]) -> bool:  # leave it to the faster robot
            mine = dist(b)[0]
            return any(
                math.hypot(b["x"] - view["positions"][r]["x"], b["y"] - view["positions"][r]["y"])
                < mine
                for r in self.robots
            )

        search = [
            b
            for b in buildings.values()
            if not b["fire"]
            and not b["searched"]
            and self._robot_at(view, b) is None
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

    # -- the record ----------------------------------------------------------------------------
    def trust_windows(self, window: float, end: float | None = None) -> list[dict[str, Any]]:
        """Latent trust per robot per window `(t_{k-1}, t_k]` of length `window` (the filter's).

        The trust decided on at view time `t` is in force from `t` until the next decision
        (piecewise constant; views that skipped ticks leave the last value in force). Per window:
        `trust_mean`, its time average, and `trust_end`, the value in force at the window's end.
        The last window ends at `end` (default: the outcome's time), as the filter's does.
        """
        if not self.trust_log:
            return []
        if end is None:
            end = float((self.outcome or {}).get("time", self.trust_log[-1][0] + self._dt))
        log = self.trust_log
        times = [t for t, _ in log]
        n = len(log)
        rows: list[dict[str, Any]] = []
        k = 1
        while (k - 1) * window < end - 1e-9:
            a, b = (k - 1) * window, min(k * window, end)
            acc = dict.fromkeys(self.robots, 0.0)
            # only the values in force during (a, b] can overlap it: from the last one that
            # starts by `a` to the last one that starts before `b` (summed in log order)
            first = max(0, bisect.bisect_right(times, a) - 1)
            stop_at = max(1, bisect.bisect_left(times, b))
            for i in range(first, min(stop_at, n)):
                start = a if i == 0 else times[i]  # the first value stands for the time before it
                stop = times[i + 1] if i + 1 < n else end
                overlap = min(stop, b) - max(start, a)
                if overlap > 0:
                    levels = log[i][1]
                    for r in self.robots:
                        acc[r] += overlap * levels[r]
            # the value in force at the window's end: the last one decided before it
            last = log[max(0, bisect.bisect_left(times, b - 1e-12) - 1)][1]
            span = b - a
            rows += [
                {
                    "robot": r,
                    "window": k,
                    "t_start": a,
                    "t_end": b,
                    "trust_mean": acc[r] / span if span > 0 else last[r],
                    "trust_end": last[r],
                }
                for r in self.robots
            ]
            k += 1
        return rows


__all__ = ["REPLY_EVENTS", "TrialPlayer"]
