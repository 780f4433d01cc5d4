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
Its command sampling and its own play are the scripted human's (`app.game.human_commands`,
`app.game.human_play`); what it sees is `observe`, what it believes `beliefs`, its record of
latent trust `record`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from app.constants import ROBOTS
from app.game.human_commands import CommandSampler
from app.game.human_play import Pace, next_action
from app.game.inputs import Input, answer_presence
from app.participants.beliefs import Positions, most_needed, pointless
from app.participants.observe import REPLY_EVENTS, message_events, successes
from app.participants.record import trust_windows
from app.participants.settings import ParticipantSettings
from app.participants.traits import Traits
from app.participants.trust import LatentTrust
from app.trust.statistics import STATISTIC_NAMES, StatisticsTracker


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
        c, actions = settings.commands, settings.actions
        self.sampler = CommandSampler(
            [c.theta[n] for n in STATISTIC_NAMES],
            self.robots,
            rng,
            memory=memory,
            min_gap=c.min_gap,
            max_commands=c.max_per_trial,
        )
        self.pace = Pace(rng, actions.reaction_time * traits.reaction, actions.command_cost)
        self._talk = math.exp(traits.rate_offset)  # the participant's hazard factor
        self._last_tick: int | None = None
        self._presence_answered: set[int] = set()  # the attention questions answered
        self._prev: dict[str, Any] | None = None
        self._followed: dict[str, float] = {}  # robot -> time it last accepted an instruction
        self._shown = False
        self._positions: Positions = {}
        self._dt = 0.1
        self.finished = False
        #: (view time, {robot: trust}) for every tick interval the player decided on
        self.trust_log: list[tuple[float, dict[str, float]]] = []
        self.events: list[tuple[float, str, str]] = []  # (time, robot, trust event kind)
        self.outcome: dict[str, Any] | None = None

    @property
    def tracker(self) -> StatisticsTracker:
        """The statistics of its commands so far (the trust filter's class)."""
        return self.sampler.tracker

    @property
    def commands(self) -> list[tuple[float, Input]]:
        """(view time decided at, command) of every command sent."""
        return self.sampler.commands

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
        self._read_messages(view)
        self._observe_world(view, t)
        self._prev = view
        if view.get("outcome") is not None:
            self._finish(view, t)
            return []
        looks_pointless, self._positions = pointless(view, self.robots, self._positions)
        self.trust.relax(dt, looks_pointless)
        trust = self.trust.snapshot()
        self.trust_log.append((t, trust))
        inputs: list[Input] = []
        self.pace.see(view["human"], t)
        if self.pace.ready(t):
            action = next_action(view, self.robots)
            if action is not None:
                inputs.append(action)
        command = self.sampler.sample(t, dt, trust, self._where(view, t), scale=self._talk)
        if command is not None:
            inputs.append(command)
            self.pace.commanded(t)
        present = answer_presence(view, self._presence_answered)  # no random draw: the
        if present is not None:  # game without the question plays as before
            inputs.append(present)
        return inputs

    def _where(self, view: dict[str, Any], t: float) -> Callable[[str], int]:
        """Where an instruction sends a robot: where the participant believes it is needed."""
        return lambda robot: most_needed(view, robot, self.sampler.taken(robot, t))

    # -- what it sees --------------------------------------------------------------------------
    def _event(self, t: float, robot: str, kind: str) -> None:
        self.trust.event(robot, kind)
        self.events.append((t, robot, kind))

    def _read_messages(self, view: dict[str, Any]) -> None:
        for m in self.sampler.read(view["messages"]):
            robot = m["sender"]
            if robot not in self.robots:
                continue
            for kind in message_events(m):
                self._event(m["time"], robot, kind)
            if m["type"] == "comply":
                self._followed[robot] = float(m["time"])

    def _observe_world(self, view: dict[str, Any], t: float) -> None:
        gas = view.get("gas")
        if gas is not None and gas.get("source") == "shown" and not self._shown:
            self._shown = True
            for r in self.robots:
                self._event(t, r, "shown_state")
        if self._prev is not None:
            for robot in successes(self._prev, view, self.robots):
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

    # -- the record ----------------------------------------------------------------------------
    def trust_windows(self, window: float, end: float | None = None) -> list[dict[str, Any]]:
        """Latent trust per robot per window of length `window` (`record.trust_windows`); the
        last window ends at `end`, by default the outcome's time, as the filter's does."""
        if not self.trust_log:
            return []
        if end is None:
            end = float((self.outcome or {}).get("time", self.trust_log[-1][0] + self._dt))
        return trust_windows(self.trust_log, self.robots, window, end)


__all__ = ["REPLY_EVENTS", "TrialPlayer"]
