"""How a synthetic human talks to the robots: the BREM's hazards, sampled one tick at a time.

Both synthetic humans (`app.game.scripted_human.ScriptedHuman` and the participant model's
`app.participants.player.TrialPlayer`) send their commands through a `CommandSampler`. It keeps
its own `app.trust.statistics.StatisticsTracker` (the trust filter's class), fed with every
relational event of the view's message log in log order (`read`), so a command is sampled with
exactly the statistics the filter scores it with (SPEC §3).

For the tick interval `(t, t + dt]` (`sample`) it takes the hazards
`lambda_d = scale · exp(theta · S_d)` of the dyads `(H, robot, kind)` under the statistics
after every event up to `t` and the latent trust, and sends at most one command: with
probability `1 - exp(-dt · sum_d lambda_d)` one, of dyad `d` with probability
`lambda_d / sum lambda` (one uniform draw for whether, a second for which). The command applies
at the next tick, before that tick's robot replies, so in the log it is scored with the
statistics used to sample it; the tick discretisation is the only approximation of the
continuous-time model. Optional caps (a person's): no command within `min_gap` s of the last
(counted from when it applies), at most `max_commands` in the trial; a capped interval draws
nothing. An *inquire* is "Status?"; an *instruct* goes to the building the caller believes the
robot is needed at, and the sampler remembers it (`taken`), so a caller can avoid sending both
robots to the same place.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from app.game.inputs import Input, Inquire, Instruct
from app.trust.events import INQUIRE, RelationalEvent
from app.trust.statistics import StatisticsTracker

#: s during which a building sent to one robot is avoided for the other
TAKEN_FOR = 20.0


class CommandSampler:
    """A synthetic human's commands: BREM hazards under its latent trust, drawn from `rng`."""

    def __init__(
        self,
        theta: Sequence[float] | np.ndarray,
        robots: Sequence[str],
        rng: np.random.Generator,
        *,
        memory: float = 30.0,
        min_gap: float = 0.0,
        max_commands: int | None = None,
    ) -> None:
        self.theta = np.asarray(theta, dtype=float)
        self.robots = tuple(robots)
        self.rng = rng
        self.tracker = StatisticsTracker(self.robots, memory=memory)
        self.min_gap = float(min_gap)
        self.max_commands = max_commands
        self._seen = 0  # messages of the view already fed to the tracker
        self._last_applies = -math.inf  # when the last command applied
        self._sent: dict[str, tuple[int, float]] = {}  # robot -> (building, time) instructed
        #: (view time decided at, command), in order
        self.commands: list[tuple[float, Input]] = []

    def read(self, messages: Sequence[Mapping[str, Any]]) -> Sequence[Mapping[str, Any]]:
        """Feed the messages of the view not seen yet to the tracker; returns them."""
        new = messages[self._seen :]
        for m in new:
            self.tracker.add(
                RelationalEvent(m["time"], m["sender"], m["receiver"], m["type"], m["weight"])
            )
        self._seen = len(messages)
        return new

    def taken(self, robot: str, t: float) -> set[int]:
        """Buildings another robot was instructed to go to in the last `TAKEN_FOR` s."""
        return {b for r, (b, when) in self._sent.items() if r != robot and t - when < TAKEN_FOR}

    def capped(self, t: float, dt: float) -> bool:
        """Whether no command may come in `(t, t + dt]`: the trial's limit is reached, or the
        last command's least gap has not passed by the interval's end."""
        if self.max_commands is not None and len(self.commands) >= self.max_commands:
            return True
        return t + dt < self._last_applies + self.min_gap - 1e-9

    def sample(
        self,
        t: float,
        dt: float,
        trust: Mapping[str, float],
        where: Callable[[str], int],
        scale: float = 1.0,
    ) -> Input | None:
        """At most one command for the interval `(t, t + dt]`; `where(robot)`: an instruction's
        building; `scale` multiplies every hazard (a person's talkativeness)."""
        if self.capped(t, dt):
            return None
        rates = self.tracker.rates(self.theta, trust)
        if scale != 1.0:
            rates = rates * scale
        total = float(rates.sum())
        if self.rng.random() >= -math.expm1(-dt * total):
            return None
        pick = self.rng.random() * total
        index = min(int(np.searchsorted(np.cumsum(rates), pick, side="right")), len(rates) - 1)
        _, robot, kind = self.tracker.dyads[index]
        if kind == INQUIRE:
            command: Input = Inquire(robot)
        else:
            building = where(robot)
            self._sent[robot] = (building, t)
            command = Instruct(robot, building)
        self._last_applies = t + dt  # it applies at the next tick
        self.commands.append((t, command))
        return command


__all__ = ["TAKEN_FOR", "CommandSampler"]
