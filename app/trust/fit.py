"""Maximum likelihood (or MAP) estimation of theta by Newton–Raphson (SPEC §3, grounding).

``loglike``, ``score`` and ``hessian`` are pure functions of ``theta`` and a Design (see
app.trust.design). ``fit_brem`` maximises them with the generic maximiser of
app.trust.newton and adds the checks of the model (empty risk set, trust not identifiable,
separation, singular Hessian) and the optional Gaussian prior ``N(theta_pop, 1/tau)`` per
coefficient:

    log p(theta) = log L(theta) - (tau / 2) * ||theta - theta_pop||^2

whose maximiser is the MAP estimate; standard errors then come from the penalised Hessian.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from app.trust.design import Design
from app.trust.errors import (
    ConvergenceError,
    ConvergenceWarning,
    EmptyRiskSetError,
    NotIdentifiableError,
    NumericalError,
    SeparationError,
    SingularHessianError,
)
from app.trust.newton import DECREMENT_TOL, MAX_HALVINGS, MAX_ITER, STEP_TOL, NewtonResult, newton
from app.trust.statistics import STATISTIC_NAMES

#: A coefficient beyond this magnitude (on statistics of order 1) signals separation.
SEPARATION_BOUND = 30.0


# -- the likelihood as pure functions ------------------------------------------------------
def _hazard(theta: np.ndarray, design: Design) -> tuple[float, np.ndarray | None]:
    """(log of the cumulative hazard sum(exposure·exp(eta)), the weights exposure·exp(eta)).

    The max linear predictor is subtracted before exp; the weights are None when they overflow.
    """
    eta = design.X @ np.asarray(theta, dtype=float)
    if eta.size == 0:
        return -math.inf, np.zeros(0)
    m = float(eta.max())
    scaled = design.exposure * np.exp(eta - m)
    s = float(scaled.sum())
    log_cum = m + math.log(s) if s > 0 else -math.inf
    if m > 700.0:
        return log_cum, None
    with np.errstate(over="ignore"):
        return log_cum, scaled * math.exp(m)


def _loglike(theta: np.ndarray, design: Design, log_cum: float) -> float:
    if log_cum > 709.0:
        return -math.inf
    return float(design.event_sum @ theta) - (math.exp(log_cum) if log_cum > -math.inf else 0.0)


def _checked(w: np.ndarray | None) -> np.ndarray:
    if w is None or not np.all(np.isfinite(w)):
        raise NumericalError("the hazard overflows at this theta (exp of the linear predictor)")
    return w


def loglike(theta: np.ndarray, design: Design) -> float:
    """log L(theta) = sum over events of theta·S − sum(exposure·exp(eta)); −inf on overflow."""
    return _loglike(np.asarray(theta, dtype=float), design, _hazard(theta, design)[0])


def score(theta: np.ndarray, design: Design) -> np.ndarray:
    """Gradient of log L: sum over events of S − sum over rows of exposure·lambda·S."""
    return design.event_sum - design.X.T @ _checked(_hazard(theta, design)[1])


def hessian(theta: np.ndarray, design: Design) -> np.ndarray:
    """Hessian of log L: −sum over rows of exposure·lambda·S Sᵀ (negative semi-definite)."""
    w = _checked(_hazard(theta, design)[1])
    return -(design.X.T * w) @ design.X


class _Evaluator:
    """loglike, score and hessian of one design, sharing exp(eta) between calls at one theta."""

    def __init__(self, design: Design) -> None:
        self.design = design
        self._key: bytes | None = None
        self._value: tuple[float, np.ndarray | None] = (0.0, None)

    def _at(self, theta: np.ndarray) -> tuple[float, np.ndarray | None]:
        key = theta.tobytes()
        if key != self._key:
            self._value = _hazard(theta, self.design)
            self._key = key
        return self._value

    def loglike(self, theta: np.ndarray) -> float:
        return _loglike(theta, self.design, self._at(theta)[0])

    def score(self, theta: np.ndarray) -> np.ndarray:
        return self.design.event_sum - self.design.X.T @ _checked(self._at(theta)[1])

    def hessian(self, theta: np.ndarray) -> np.ndarray:
        w = _checked(self._at(theta)[1])
        return -(self.design.X.T * w) @ self.design.X


# -- the model fit ------------------------------------------------------------------------------
@dataclass(frozen=True)
class FitResult:
    """theta (MLE or MAP), standard errors, log L at theta, and how the fit went."""

    theta: np.ndarray
    se: np.ndarray
    cov: np.ndarray
    loglik: float
    objective: float
    converged: bool
    iterations: int
    n_events: int
    names: tuple[str, ...] = STATISTIC_NAMES
    tau: float | None = None
    message: str = ""
    theta_pop: np.ndarray | None = field(default=None, repr=False)

    def params(self) -> dict[str, float]:
        return dict(zip(self.names, map(float, self.theta), strict=True))

    def to_dict(self) -> dict[str, object]:
        """The JSON of ``sartrust fit``: theta, se, loglik, converged, iterations, events."""
        return {
            "theta": self.params(),
            "se": dict(zip(self.names, map(float, self.se), strict=True)),
            "loglik": float(self.loglik),
            "converged": bool(self.converged),
            "iterations": int(self.iterations),
            "events": int(self.n_events),
        }

    def summary(self) -> str:
        kind = f"MAP (Gaussian prior, tau={self.tau:g})" if self.tau else "maximum likelihood"
        lines = [
            f"BREM fit, {kind}: {self.n_events} events, log L = {self.loglik:.6f}, "
            f"converged={self.converged} in {self.iterations} iterations",
            f"{'statistic':<18}{'theta':>12}{'se':>12}{'z':>9}",
        ]
        for name, b, s in zip(self.names, self.theta, self.se, strict=True):
            lines.append(f"{name:<18}{b:12.6f}{s:12.6f}{b / s:9.2f}")
        return "\n".join(lines)


def theta_vector(theta: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
    """theta as a vector in STATISTIC_NAMES order, from a mapping by name or a sequence."""
    if isinstance(theta, Mapping):
        missing = [n for n in STATISTIC_NAMES if n not in theta]
        extra = [n for n in theta if n not in STATISTIC_NAMES]
        if missing or extra:
            raise ValueError(f"theta: missing {missing}, unknown {extra}")
        vec = np.array([float(theta[n]) for n in STATISTIC_NAMES])
    else:
        vec = np.asarray(theta, dtype=float).reshape(-1)
        if vec.shape != (len(STATISTIC_NAMES),):
            raise ValueError(f"theta must have {len(STATISTIC_NAMES)} values, got {vec.shape}")
    if not np.all(np.isfinite(vec)):
        raise ValueError("theta must be finite")
    return vec


def _vector_for(names: Sequence[str]) -> Callable[..., np.ndarray]:
    """theta_vector for the paper's names, the extension's ModelSpec.theta_vector otherwise."""
    if tuple(names) == STATISTIC_NAMES:
        return theta_vector
    from app.trust.model import spec_of_names

    return spec_of_names(names).theta_vector


def check_identifiable(design: Design, *, penalised: bool = False) -> None:
    """Raise EmptyRiskSetError, NotIdentifiableError or SeparationError before fitting.

    Trust is not identifiable when, in every trial, all robots have the same reported trust:
    the trust column is then a per-trial constant, confounded with the baselines.
    """
    if design.n_events == 0:
        raise EmptyRiskSetError(
            "no modelled events (inquire/instruct from the human): nothing to fit"
        )
    if not np.any(design.exposure > 0):
        raise EmptyRiskSetError("no time at risk: every trial has zero length")
    equal = all(len(set(g.values())) <= 1 for g in design.trust.values())
    if equal:
        shown = "; ".join(
            f"{t}: " + ", ".join(f"{r}={v:g}" for r, v in g.items())
            for t, g in list(design.trust.items())[:3]
        )
        raise NotIdentifiableError(
            "trust not identifiable: the reported trusts of the robots are equal within every "
            f"trial ({shown}), so the trust statistic is collinear with the baselines",
            statistic="trust",
        )
    if penalised:
        return  # a Gaussian prior makes every other coefficient estimable
    for c, name in enumerate(design.names[:2]):
        if not np.any(design.y * design.X[:, c]):
            kind = name.removeprefix("baseline_")
            raise SeparationError(
                f"no {kind} events: {name} has no finite maximum likelihood estimate (-inf)",
                statistic=name,
            )
    for c, name in enumerate(design.names):
        if not name.startswith("trust") and not np.any(design.X[:, c] != 0):
            raise NotIdentifiableError(
                f"{name} not identifiable: it is zero throughout these data", statistic=name
            )


def _start(design: Design) -> np.ndarray:
    theta = np.zeros(len(design.names))
    for c in (0, 1):
        rows = design.X[:, c] > 0
        n = float(design.y[rows].sum())
        exposure = float(design.exposure[rows].sum())
        if n > 0 and exposure > 0:
            theta[c] = math.log(n / exposure)
    return theta


def fit_brem(
    design: Design,
    *,
    theta_pop: Mapping[str, float] | Sequence[float] | np.ndarray | None = None,
    tau: float | None = None,
    start: Mapping[str, float] | Sequence[float] | np.ndarray | None = None,
    on_nonconvergence: str = "raise",
    step_tol: float = STEP_TOL,
    decrement_tol: float = DECREMENT_TOL,
    max_iter: int = MAX_ITER,
) -> FitResult:
    """Fit theta to `design` by Newton–Raphson: MLE, or MAP when `tau` (with `theta_pop`) is set.

    `tau` is the prior precision of every coefficient (``theta_pop`` defaults to zero).
    Raises EmptyRiskSetError, NotIdentifiableError ("trust not identifiable" when the robots'
    reported trusts are equal), SeparationError (a coefficient diverges; without a prior only),
    SingularHessianError, or ConvergenceError — a ConvergenceWarning instead when
    ``on_nonconvergence="warn"``, the result then carrying ``converged=False``.
    """
    if on_nonconvergence not in ("raise", "warn"):
        raise ValueError("on_nonconvergence must be 'raise' or 'warn'")
    p = len(design.names)
    penalised = tau is not None and tau > 0
    check_identifiable(design, penalised=penalised)
    if tau is not None and not (math.isfinite(tau) and tau >= 0):
        raise ValueError(f"tau must be finite and >= 0, got {tau}")
    vector = _vector_for(design.names)
    mu = vector(theta_pop) if theta_pop is not None else np.zeros(p)
    prec = float(tau) if penalised and tau is not None else 0.0

    ev = _Evaluator(design)

    def f(th: np.ndarray) -> float:
        return ev.loglike(th) - 0.5 * prec * float((th - mu) @ (th - mu))

    def grad(th: np.ndarray) -> np.ndarray:
        return ev.score(th) - prec * (th - mu)

    def hess(th: np.ndarray) -> np.ndarray:
        return ev.hessian(th) - prec * np.eye(p)

    x0 = vector(start) if start is not None else (mu.copy() if penalised else _start(design))
    res = newton(
        f, grad, hess, x0, step_tol=step_tol, decrement_tol=decrement_tol, max_iter=max_iter
    )
    if not penalised:
        big = np.abs(res.params) > SEPARATION_BOUND
        if np.any(big):
            name = design.names[int(np.argmax(np.abs(res.params)))]
            raise SeparationError(
                f"{name} diverges (|theta| > {SEPARATION_BOUND:g}): the data separate it, "
                "so its maximum likelihood estimate is infinite; use a prior (--ridge)",
                statistic=name,
            )
    try:
        np.linalg.cholesky(-res.hessian)
        cov = np.linalg.solve(-res.hessian, np.eye(p))
    except np.linalg.LinAlgError:
        raise SingularHessianError(
            "the Hessian at the estimate is singular: standard errors do not exist"
        ) from None
    se = np.sqrt(np.diag(cov))
    result = FitResult(
        theta=res.params,
        se=se,
        cov=cov,
        loglik=ev.loglike(res.params),
        objective=res.objective,
        converged=res.converged,
        iterations=res.iterations,
        n_events=design.n_events,
        names=design.names,
        tau=prec if penalised else None,
        message=res.message,
        theta_pop=mu if penalised else None,
    )
    if not res.converged:
        msg = f"Newton-Raphson did not converge: {res.message}"
        if on_nonconvergence == "raise":
            raise ConvergenceError(msg, result=result)
        warnings.warn(msg, ConvergenceWarning, stacklevel=2)
    return result


__all__ = [
    "DECREMENT_TOL",
    "MAX_HALVINGS",
    "MAX_ITER",
    "SEPARATION_BOUND",
    "STEP_TOL",
    "FitResult",
    "NewtonResult",
    "check_identifiable",
    "fit_brem",
    "hessian",
    "loglike",
    "newton",
    "score",
    "theta_vector",
]
