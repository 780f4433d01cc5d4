"""The filter's beliefs before and beside the commands: the prior over the trust grid
(uniform, or centred on the reported trust `G0`) and a trust-probe answer as an observation."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.trust.options import PRIORS
from app.trust.risk import GRID

#: Standard deviation of the G0-centred prior.
PRIOR_SD = 0.15
#: sd of the noise of a trust-probe answer, read as an observation of trust (probe_update).
PROBE_SD = 0.15


def prior_distribution(
    g0: float | None = None, grid: np.ndarray = GRID, sd: float = PRIOR_SD
) -> np.ndarray:
    """pi_0 over `grid`: uniform if `g0` is None, else ∝ exp(−(g − g0)² / (2 sd²))."""
    if g0 is None:
        return np.full(len(grid), 1.0 / len(grid))
    if not 0.0 <= g0 <= 1.0:
        raise ValueError(f"reported trust G0 must be in [0, 1], got {g0}")
    log_p = -((grid - g0) ** 2) / (2.0 * sd * sd)
    p = np.exp(log_p - log_p.max())
    return p / p.sum()


def probe_update(
    posterior: Sequence[float] | np.ndarray,
    answer: float,
    sd: float = PROBE_SD,
    grid: np.ndarray = GRID,
) -> np.ndarray:
    """A posterior over `grid` after a trust-probe answer `answer` in [0, 1]:
    ``pi(g) ∝ pi(g) exp(−(answer − g)² / (2 sd²))`` (the answer is trust plus normal noise)."""
    if not 0.0 <= answer <= 1.0:
        raise ValueError(f"probe answer must be in [0, 1], got {answer}")
    p = np.asarray(posterior, dtype=float)
    with np.errstate(divide="ignore"):
        row = np.log(p) - (answer - grid) ** 2 / (2.0 * sd * sd)
    row = row - row.max()
    out = np.exp(row)
    return out / out.sum()


__all__ = ["PRIORS", "PRIOR_SD", "PROBE_SD", "prior_distribution", "probe_update"]
