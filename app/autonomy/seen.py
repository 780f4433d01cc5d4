"""The outcomes a participant's view shows the robots achieve or fail, from the game's events.

The trust-dynamics model (app.trust.dynamics) reads a robot's messages (comply, refuse, report,
repair: relational events) and what the map shows it do (``app.trust.outcomes.Outcome``). Live,
those come from the engine's game events of the tick; offline, from the stored ``game_events``
rows of the trial, in (tick, position) order: the same events, so the same outcomes.

- ``success`` of robot R: a fire R put out (``fire_out``), a building R searched
  (``victims_revealed``), a victim R delivered to the shelter (``victim_delivered``), the gas
  leak R shut (``gas_shut``) — each shown on the map as it happens;
- ``failure`` of every robot: the game lost (``outcome`` with result failure: the explosion or
  the time limit; a game abandoned by a disconnect is not a failure the participant saw).

What the view shows a robot do between outcomes (``IdleWatch``): the seconds it is seen *idle*,
heading for or standing at a building that needs nobody as far as the view tells (searched,
no fire, no victim waiting, not the gas leak the view shows), each tick judged from the human
view of that tick and the robots' positions one view before. Live, from the view the server
sends each tick; offline, from the views of a replay of the stored trial (its seed and
``inputs.csv`` replay the game exactly, ``app.game.engine.replay``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from app.game.engine import Game
from app.game.human_play import idle_robots
from app.game.inputs import Input
from app.trust.outcomes import FAILURE, SUCCESS, Exposure, Outcome

#: game event kinds that are a success of their actor, when the actor is a robot
SUCCESS_EVENTS = frozenset({"fire_out", "victims_revealed", "victim_delivered", "gas_shut"})
#: outcome reasons of a lost game the participant saw
LOST = frozenset({"explosion", "time_limit"})
#: the game event kinds that can be an outcome the view shows (a robot's success, or the game's end)
SEEN_EVENT_KINDS: tuple[str, ...] = (*sorted(SUCCESS_EVENTS), "outcome")


def seen_outcome(
    time: float, kind: str, actor: str | None, data: Mapping[str, Any], robots: Sequence[str]
) -> list[Outcome]:
    """The outcomes one game event shows (none for most events)."""
    if kind in SUCCESS_EVENTS:
        return (
            [Outcome(float(time), actor, SUCCESS)] if actor is not None and actor in robots else []
        )
    if kind == "outcome" and data.get("result") == "failure" and data.get("reason") in LOST:
        return [Outcome(float(time), r, FAILURE) for r in robots]
    return []


def seen_outcomes(
    events: Iterable[tuple[float, str, str | None, Mapping[str, Any]]], robots: Sequence[str]
) -> list[Outcome]:
    """The outcomes of game events ``(time, kind, actor, data)`` given in log order."""
    out: list[Outcome] = []
    for time, kind, actor, data in events:
        out.extend(seen_outcome(time, kind, actor, data or {}, robots))
    return out


class IdleWatch:
    """The seconds each robot is seen idle, from the human view of every tick in order.

    ``see(view)`` per tick (the tick's interval since the previous view counts as idle for the
    robots idle in this view); ``exposures`` the stretches, one per robot and `chunk` seconds
    of game time (ending at the chunk's last idle view), in time order."""

    def __init__(self, robots: Sequence[str], chunk: float = 1.0) -> None:
        self.robots = tuple(robots)
        self.chunk = float(chunk)
        self._before: dict[str, tuple[float, float]] = {}
        self._last: float | None = None
        self._open: dict[str, tuple[int, float, float]] = {}  # robot -> (chunk, end, seconds)
        self._done: list[Exposure] = []

    def see(self, view: Mapping[str, Any]) -> None:
        t = float(view["time"])
        dt = 0.0 if self._last is None else t - self._last
        self._last = t
        idle = idle_robots(view, self.robots, self._before) if dt > 0 else []
        self._before = {
            r: (float(view["positions"][r]["x"]), float(view["positions"][r]["y"]))
            for r in self.robots
        }
        k = math.ceil(t / self.chunk - 1e-9)
        for r in idle:
            c = self._open.get(r)
            if c is not None and c[0] != k:
                self._close(r)
                c = None
            self._open[r] = (k, t, dt + (c[2] if c is not None else 0.0))

    def _close(self, r: str) -> None:
        _, end, seconds = self._open.pop(r)
        self._done.append(Exposure(end, r, seconds))

    def take(self, until: float) -> list[Exposure]:
        """The stretches that end by `until` (the chunks up to it closed), removed from the
        watch: what a window ending at `until` has seen (live, per window)."""
        last = math.ceil(until / self.chunk - 1e-9)
        for r, (k, _, _) in list(self._open.items()):
            if k <= last:
                self._close(r)
        out = sorted(
            (x for x in self._done if x.time <= until),
            key=lambda x: (x.time, self.robots.index(x.robot)),
        )
        self._done = [x for x in self._done if x.time > until]
        return out

    @property
    def exposures(self) -> list[Exposure]:
        for r in list(self._open):
            self._close(r)
        self._done.sort(key=lambda x: (x.time, self.robots.index(x.robot)))
        return list(self._done)


def replay_exposures(
    game: Game,
    inputs: Mapping[int, Sequence[Input]],
    robots: Sequence[str] | None = None,
    *,
    until_tick: int | None = None,
    window: float | None = None,
) -> list[Exposure]:
    """The idle stretches of a stored trial: `game` at tick 0 (app.game.stored.build_game)
    stepped with its applied `inputs` by tick (app.game.stored.applied_inputs) to its outcome
    (or to `until_tick`, a trial without one), the watch fed as the study controller feeds it
    live: the human view after every tick that did not end the game. Each stretch is the one
    the live filter saw, whatever the trial's model (the watch is a function of the views).

    With the live filter's `window` (its length in s) the stretches are also cut where the
    controller takes them (``IdleWatch.take`` at each window end ``k·window``, on the first
    tick at or after it that does not end the game), as it is live: a window end inside a
    second of game time splits that second's stretch in two. Without it (or with a window of
    whole seconds) the stretches are the seconds of game time alone."""
    watch = IdleWatch(game.robots if robots is None else robots)
    out: list[Exposure] = []
    k = 1
    while game.outcome is None and (until_tick is None or game.tick < until_tick):
        result = game.step(inputs.get(game.tick + 1, ()))
        if game.outcome is None:
            watch.see(game.human_view())
            if window is not None and result.time >= k * window - 1e-9:
                out += watch.take(k * window)
                k += 1
    return out + watch.exposures


__all__ = [
    "LOST",
    "SEEN_EVENT_KINDS",
    "SUCCESS_EVENTS",
    "IdleWatch",
    "replay_exposures",
    "seen_outcome",
    "seen_outcomes",
]
