"""A synthetic participant through a whole study: traits, latent trust, trials and answers.

`SyntheticParticipant(seed, settings)` draws its traits once; its latent trust persists from
trial to trial (relaxing toward the set point over the `intermission` between trials), so the
trust survey after practice, the per-trial probes and the questionnaires after each condition
all come from the trust its experience left. Everything is seeded: the same seed, settings and
views give the same inputs and answers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.participants.player import TrialPlayer
from app.participants.settings import DEFAULT_PARTICIPANTS, ParticipantSettings
from app.participants.traits import ROBOTS, Traits, draw_traits, participant_rng
from app.participants.trust import LatentTrust

#: s of game-free time between two trials (the pages in between): trust relaxes over it
INTERMISSION = 30.0


@dataclass
class Experience:
    """What a participant remembers of one condition (for its questionnaire and preference)."""

    trials: int = 0
    successes: int = 0
    commands: int = 0
    refusals: int = 0
    trust: list[float] = field(default_factory=list)  # mean latent trust at each trial's end

    @property
    def success_rate(self) -> float:
        return self.successes / self.trials if self.trials else 0.5

    @property
    def mean_trust(self) -> float:
        return float(np.mean(self.trust)) if self.trust else 0.5


class SyntheticParticipant:
    """One synthetic participant (deterministic given `seed` and `settings`)."""

    def __init__(
        self,
        seed: int,
        settings: ParticipantSettings = DEFAULT_PARTICIPANTS,
        robots: Sequence[str] = ROBOTS,
    ) -> None:
        self.seed = int(seed)
        self.settings = settings
        self.robots = tuple(robots)
        self.traits: Traits = draw_traits(settings, self.seed, self.robots)
        self.trust = LatentTrust(
            settings.trust, self.traits.initial, self.traits.set_point, self.traits.sensitivity
        )
        self._answers = participant_rng(self.seed, 2)
        self.trials: list[TrialPlayer] = []
        self.experience: dict[str, Experience] = {}
        self.current: TrialPlayer | None = None

    # -- trials --------------------------------------------------------------------------------
    def start_trial(self, condition: str | None = None, memory: float = 30.0) -> TrialPlayer:
        """A player for the next trial (`condition` None for practice), sharing this trust."""
        if self.trials:
            self.trust.relax(INTERMISSION)
        n = len(self.trials)
        player = TrialPlayer(
            self.settings,
            self.traits,
            self.trust,
            participant_rng(self.seed, 1, n),
            self.robots,
            memory=memory,
            condition=condition,
        )
        self.trials.append(player)
        self.current = player
        return player

    def end_trial(self, player: TrialPlayer) -> None:
        """Remember how the trial went (call once its final view has been decided on)."""
        condition = player.condition
        if condition is None:
            return
        exp = self.experience.setdefault(condition, Experience())
        exp.trials += 1
        exp.successes += int((player.outcome or {}).get("result") == "success")
        exp.commands += len(player.commands)
        exp.refusals += sum(1 for _, _, k in player.events if k.startswith("refusal"))
        exp.trust.append(float(np.mean([self.trust.level[r] for r in self.robots])))

    def practice_choice(self, done: int) -> str:
        """'another' or 'done' on the practice page after `done` practice trials."""
        return "another" if done < self.traits.practice_trials else "done"

    # -- answers -------------------------------------------------------------------------------
    def _rating(self, value01: float, low: int, high: int) -> int:
        """A rating on [low, high] of a belief in [0, 1]: bias and noise in points of 0-10."""
        s = self.settings.surveys
        scale = (high - low) / 10.0
        points = 10.0 * value01 + self.traits.rating_bias + float(self._answers.normal(0, s.noise))
        return int(np.clip(round(low + scale * points), low, high))

    def trust_ratings(self, low: int = 0, high: int = 10) -> dict[str, int]:
        """The trust survey or a trust probe: one rating per robot from its latent trust."""
        return {r: self._rating(self.trust.level[r], low, high) for r in self.robots}

    def _belief(self, item: str, exp: Experience) -> float:
        """What an item asks about, in [0, 1], from the condition's experience."""
        trust, success = exp.mean_trust, exp.success_rate
        per_trial = exp.commands / exp.trials if exp.trials else 20.0
        busy = min(1.0, per_trial / self.settings.commands.max_per_trial)
        refused = min(1.0, exp.refusals / max(1, exp.trials) / 5.0)
        beliefs = {
            "easy": 0.5 * success + 0.5 * (1.0 - busy),
            "helpful": 0.5 * trust + 0.5 * success,
            "trust": trust,
            "member": 0.7 * trust + 0.3 * (1.0 - refused),
            "improve": 0.6 * trust + 0.4 * success,
        }
        return beliefs.get(item, 0.5 * trust + 0.5 * success)

    def questionnaire(self, items: Sequence[Any], condition: str) -> dict[str, int]:
        """The fluency items (id, min, max) after `condition`."""
        exp = self.experience.get(condition, Experience())
        return {it.id: self._rating(self._belief(it.id, exp), it.min, it.max) for it in items}

    def workload(self, items: Sequence[Any], condition: str) -> dict[str, int]:
        """NASA-TLX items: workload rises with commands and failures (performance: success)."""
        exp = self.experience.get(condition, Experience())
        per_trial = exp.commands / exp.trials if exp.trials else 20.0
        load = 0.5 * min(1.0, per_trial / self.settings.commands.max_per_trial) + 0.5 * (
            1.0 - exp.success_rate
        )
        return {
            it.id: self._rating(
                exp.success_rate if it.id == "performance" else load, it.min, it.max
            )
            for it in items
        }

    def preference(self, conditions: Sequence[str]) -> str:
        """The condition it would rather work with: softmax over trust and success."""
        scores = []
        for c in conditions:
            exp = self.experience.get(c, Experience())
            scores.append(0.5 * exp.mean_trust + 0.5 * exp.success_rate)
        z = np.array(scores) / self.settings.surveys.preference_temperature
        p = np.exp(z - z.max())
        p /= p.sum()
        return conditions[int(self._answers.choice(len(conditions), p=p))]

    def attention(self, expected: int, low: int = 0, high: int = 10) -> int:
        if self._answers.random() < self.settings.surveys.attention_lapse:
            return int(self._answers.integers(low, high + 1))
        return int(expected)

    def demographics(self) -> dict[str, Any]:
        return {"age": int(self._answers.integers(18, 65))}

    # -- the record ----------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "traits": self.traits.to_dict(),
            "trust": self.trust.snapshot(),
            "experience": {
                c: {
                    "trials": e.trials,
                    "success_rate": e.success_rate,
                    "mean_trust": e.mean_trust,
                    "commands": e.commands,
                }
                for c, e in self.experience.items()
            },
        }


def mean_trust(levels: Mapping[str, float]) -> float:
    return float(math.fsum(levels.values()) / len(levels))


__all__ = ["INTERMISSION", "Experience", "SyntheticParticipant"]
