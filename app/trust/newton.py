"""A generic Newton–Raphson maximiser with named tolerances and step halving (`newton`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.trust.errors import (
    NumericalError,
    SingularHessianError,
)

#: Newton stops when the largest absolute step is below this.
STEP_TOL = 1e-10
#: ... or when no halved step increases the objective and the Newton decrement g'(-H)^-1 g / 2
#: is below this times (1 + |objective|): the optimum up to rounding.
DECREMENT_TOL = 1e-12
MAX_ITER = 100
MAX_HALVINGS = 40


@dataclass(frozen=True)
class NewtonResult:
    """The outcome of ``newton``: the last iterate and how it was reached."""

    params: np.ndarray
    objective: float
    gradient: np.ndarray
    hessian: np.ndarray
    converged: bool
    iterations: int
    message: str


def _newton_step(g: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Solve (−H) s = g through a Cholesky factor; LinAlgError if −H is not positive definite."""
    c = np.linalg.cholesky(-h)
    z = np.linalg.solve(c, g)
    return np.linalg.solve(c.T, z)


def newton(
    f: Callable[[np.ndarray], float],
    grad: Callable[[np.ndarray], np.ndarray],
    hess: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    *,
    step_tol: float = STEP_TOL,
    decrement_tol: float = DECREMENT_TOL,
    max_iter: int = MAX_ITER,
    max_halvings: int = MAX_HALVINGS,
) -> NewtonResult:
    """Maximise a concave `f` from `x0` by Newton–Raphson with step halving.

    Each step solves ``(−H) s = g`` (Cholesky, no inverse); a step that does not increase `f`
    is halved up to `max_halvings` times. Converged when the step is below `step_tol` in every
    coordinate, or when no halving increases `f` and the Newton decrement is below
    ``decrement_tol·(1 + |f|)`` (the optimum to rounding). Raises
    SingularHessianError when −H is not positive definite; never returns NaN.
    """
    x = np.asarray(x0, dtype=float).copy()
    fx = f(x)
    if not math.isfinite(fx):
        raise NumericalError("the objective is not finite at the starting point")
    g, h = grad(x), hess(x)
    for it in range(1, max_iter + 1):
        try:
            step = _newton_step(g, h)
        except np.linalg.LinAlgError:
            raise SingularHessianError(
                "the Hessian is singular or not negative definite (a statistic is constant or "
                "collinear with others on these data)"
            ) from None
        if np.max(np.abs(step)) <= step_tol:
            return NewtonResult(x, fx, g, h, True, it - 1, "Newton step below tolerance")
        decrement = float(g @ step) / 2.0
        t = 1.0
        for _ in range(max_halvings + 1):
            x_new = x + t * step
            f_new = f(x_new)
            if math.isfinite(f_new) and f_new >= fx - 1e-13 * (1.0 + abs(fx)):
                break
            t /= 2.0
        else:
            if decrement <= decrement_tol * (1.0 + abs(fx)):  # at the optimum up to rounding
                return NewtonResult(x, fx, g, h, True, it - 1, "at the optimum to rounding")
            return NewtonResult(x, fx, g, h, False, it, "step halving failed to increase f")
        x, fx = x_new, f_new
        g, h = grad(x), hess(x)
        if np.max(np.abs(t * step)) <= step_tol:
            return NewtonResult(x, fx, g, h, True, it, "step below tolerance")
    return NewtonResult(x, fx, g, h, False, max_iter, f"no convergence in {max_iter} iterations")


__all__ = ["DECREMENT_TOL", "MAX_HALVINGS", "MAX_ITER", "STEP_TOL", "NewtonResult", "newton"]
