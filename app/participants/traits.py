"""Individual differences: the per-participant values drawn once from the settings' spreads."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.constants import ROBOTS, SEED_MAX, SeedStream
from app.participants.settings import ParticipantSettings


def participant_seed(seed: int, index: int) -> int:
    """The seed of participant `index` of a study simulated with `seed`."""
    rng = np.random.default_rng([int(seed), int(index), int(SeedStream.SIMULATED)])
    return int(rng.integers(SEED_MAX))


def participant_rng(seed: int, *stream: int) -> np.random.Generator:
    """The participant's random stream `stream` (traits 0, trials 1, surveys 2, ...)."""
    return np.random.default_rng([int(seed), int(SeedStream.SYNTHETIC), *stream])


@dataclass(frozen=True)
class Traits:
    """One synthetic participant's own parameters."""

    initial: dict[str, float]  # trust per robot before the first trial
    set_point: float  # where trust relaxes to
    sensitivity: float  # multiplies every trust step (1 = the settings' sizes)
    rate_offset: float  # added to the log hazard of every command (talkativeness)
    reaction: float  # multiplies the mean reaction time
    rating_bias: float  # points added to every rating (response style)
    practice_trials: int  # how many practice trials this person chooses to play

    def to_dict(self) -> dict[str, object]:
        return {
            "initial": dict(self.initial),
            "set_point": self.set_point,
            "sensitivity": self.sensitivity,
            "rate_offset": self.rate_offset,
            "reaction": self.reaction,
            "rating_bias": self.rating_bias,
            "practice_trials": self.practice_trials,
        }


def _clip(x: float, lo: float, hi: float) -> float:
    return min(hi, max(lo, x))


def draw_traits(settings: ParticipantSettings, seed: int, robots: Sequence[str] = ROBOTS) -> Traits:
    """Draw a participant's traits (normal draws clipped to their range; log-normal factors)."""
    rng = participant_rng(seed, 0)
    t = settings.trust
    lo, hi = t.floor, 1.0 - t.floor
    initial = {r: _clip(float(rng.normal(t.initial_mean, t.initial_sd)), lo, hi) for r in robots}
    set_point = _clip(float(rng.normal(t.set_point_mean, t.set_point_sd)), lo, hi)
    sensitivity = math.exp(float(rng.normal(0.0, t.sensitivity_sd)))
    rate_offset = float(rng.normal(0.0, settings.commands.rate_sd))
    reaction = math.exp(float(rng.normal(0.0, settings.actions.reaction_sd)))
    rating_bias = float(rng.normal(0.0, settings.surveys.bias_sd))
    p_lo, p_hi = settings.practice_trials
    practice = int(rng.integers(p_lo, p_hi + 1))
    return Traits(initial, set_point, sensitivity, rate_offset, reaction, rating_bias, practice)


__all__ = ["ROBOTS", "Traits", "draw_traits", "participant_rng"]
