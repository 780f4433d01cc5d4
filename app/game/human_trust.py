"""What drives the scripted human's commands: its BREM coefficients and its latent trust.

`DEFAULT_THETA` and `MODERATE_THETA` (names = `STATISTIC_NAMES`), `theta_vector`, and the trust
specifications `ScriptedHuman` accepts: a constant, a function of game time, a
piecewise-constant schedule `[(t0, g0), (t1, g1), ...]`, or `ReactiveTrust`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from app.trust.statistics import STATISTIC_NAMES

#: The scripted human's BREM coefficients (names = STATISTIC_NAMES). Trust is the big effect: a
#: trusting human leaves the robots alone, a distrusting one micromanages (instruct rate
#: exp(1.4 - 5.5 G): 0.05/s at G = 0.8, 1.4/s at G = 0.1); inquiries are rarer (exp(-3.5 - 5.5 G):
#: 0.0004/s at 0.8, 0.017/s at 0.1). An answer from the robot lowers the urge to command it again
#: (reciprocity), which keeps the process from exciting itself; recent commands to a robot make
#: more of the same a little likelier (inertia), recent instructions all commands (command).
#: Tuned with `ReactiveTrust` so that the game is neither trivial nor hopeless (docs/engine.md).
DEFAULT_THETA: dict[str, float] = {
    "baseline_inquire": -3.5,
    "baseline_instruct": 1.4,
    "inertia": 0.1,
    "reciprocity": -0.2,
    "command": 0.05,
    "trust": -5.5,
}

#: A calmer participant for validating the trust filter with a set (constant or scheduled)
#: trust: both dyads well populated (at G = 0.5 about 5 inquiries and 10 instructions per robot
#: per trial). The game is then nearly always won (30/30 seeds at autonomy 0.9 and 0.1).
MODERATE_THETA: dict[str, float] = {
    "baseline_inquire": -2.0,
    "baseline_instruct": -1.5,
    "inertia": 0.1,
    "reciprocity": -0.2,
    "command": 0.05,
    "trust": -2.0,
}


@dataclass(frozen=True)
class ReactiveTrust:
    """Latent trust that reacts to what the human sees a robot do.

    A robot *looks wrong* to the human when it heads for, or stands at, a building the human
    believes needs nobody (searched, not burning, no injured or treated victim in view) — which
    is where a robot goes to shut a gas leak the human does not know of. While it looks wrong
    the trust relaxes towards `low` with time constant `tau_drop`, otherwise towards `high`
    with `tau_recover` (exponential relaxation per tick, starting at `start`).
    """

    high: float = 0.8
    low: float = 0.1
    start: float = 0.8
    tau_drop: float = 3.0
    tau_recover: float = 20.0

    def __post_init__(self) -> None:
        for value in (self.high, self.low, self.start):
            check_trust(value)
        if not (self.tau_drop > 0 and self.tau_recover > 0):
            raise ValueError("time constants must be positive")


TrustSpec = float | Callable[[float], float] | Sequence[tuple[float, float]]


def trust_function(spec: TrustSpec) -> Callable[[float], float]:
    if callable(spec):
        return spec
    if isinstance(spec, int | float):
        value = float(spec)
        check_trust(value)
        return lambda _t: value
    steps = sorted((float(t), float(g)) for t, g in spec)
    if not steps:
        raise ValueError("a trust schedule needs at least one (time, trust) pair")
    for _, g in steps:
        check_trust(g)
    times = [t for t, _ in steps]
    values = [g for _, g in steps]

    def piecewise(t: float) -> float:
        i = 0
        for j, start in enumerate(times):
            if start <= t:
                i = j
        return values[i]

    return piecewise


def check_trust(value: float) -> None:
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


__all__ = [
    "DEFAULT_THETA",
    "MODERATE_THETA",
    "ReactiveTrust",
    "TrustSpec",
    "check_trust",
    "theta_vector",
    "trust_function",
]
