"""Latent trust per robot: the participant's own state, moved by what it sees (pure).

Each robot's trust `g` in [floor, 1 - floor]:

- relaxes toward the personal set point `s`: `g <- s + (g - s) * exp(-dt / relax_time)`;
- drains while the robot looks pointless to the participant (heading for, or standing at, a
  building that needs nobody as far as the participant can tell): `g <- g * exp(-k * r * dt)`
  with `r = pointless_rate` and `k` the participant's sensitivity;
- jumps at an observed event: a positive step `d` closes `k * d` of the gap to 1
  (`g <- g + k d (1 - g)`), a negative one `k * d` of the gap to 0 (`g <- g - k d g`), so steps
  shrink near the bounds and trust never leaves them.

The event kinds and their step sizes (`TrustSettings`) are in `STEP_OF`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

from app.participants.settings import TrustSettings

#: event kind -> (settings field, sign); refusals with repair scale the refusal's drop
STEP_OF: dict[str, tuple[str, int]] = {
    "success": ("success", +1),
    "failure": ("failure", -1),
    "refusal": ("refusal", -1),
    "obeyed_wrong": ("obeyed_wrong", -1),
    "comply": ("comply", +1),
    "report": ("report", +1),
    "apology": ("apology", +1),
    "denial": ("denial", -1),
    "uncertainty": ("uncertainty", +1),
    "shown_state": ("shown_state", +1),
}
EVENT_KINDS = (*STEP_OF, "refusal_explained", "seek_confirmation")


class LatentTrust:
    """The latent trust of one participant in each robot."""

    def __init__(
        self,
        settings: TrustSettings,
        initial: Mapping[str, float],
        set_point: float,
        sensitivity: float = 1.0,
    ) -> None:
        self.settings = settings
        self.level = {r: self._clip(float(g)) for r, g in initial.items()}
        self.robots: Sequence[str] = tuple(self.level)
        self.set_point = float(set_point)
        self.sensitivity = float(sensitivity)
        self._factors: dict[float, tuple[float, float]] = {}  # dt -> (relaxation, drain)

    def _clip(self, g: float) -> float:
        f = self.settings.floor
        return min(1.0 - f, max(f, g))

    def step_size(self, kind: str) -> float:
        """The signed step of an event kind, before the participant's sensitivity."""
        s = self.settings
        if kind == "refusal_explained":
            return -s.refusal * s.explained
        if kind == "seek_confirmation":
            return -s.refusal * s.seek_confirmation
        try:
            name, sign = STEP_OF[kind]
        except KeyError:
            raise ValueError(f"unknown trust event {kind!r}; known: {list(EVENT_KINDS)}") from None
        return sign * float(getattr(s, name))

    def event(self, robot: str, kind: str) -> float:
        """Apply an observed event to `robot`'s trust; returns the new level."""
        d = min(1.0, self.sensitivity * abs(self.step_size(kind)))
        g = self.level[robot]
        g = g + d * (1.0 - g) if self.step_size(kind) > 0 else g - d * g
        self.level[robot] = self._clip(g)
        return self.level[robot]

    def relax(self, dt: float, pointless: Iterable[str] = ()) -> None:
        """`dt` seconds pass; robots in `pointless` look pointless all that time."""
        if dt <= 0:
            return
        factors = self._factors.get(dt)
        if factors is None:  # the same dt (one tick) nearly always: compute its factors once
            s = self.settings
            factors = self._factors[dt] = (
                math.exp(-dt / s.relax_time),
                math.exp(-self.sensitivity * s.pointless_rate * dt),
            )
        keep, drain = factors
        looks_pointless = set(pointless)
        for r in self.robots:
            g = self.set_point + (self.level[r] - self.set_point) * keep
            if r in looks_pointless:
                g *= drain
            self.level[r] = self._clip(g)

    def snapshot(self) -> dict[str, float]:
        return dict(self.level)


__all__ = ["EVENT_KINDS", "STEP_OF", "LatentTrust"]
