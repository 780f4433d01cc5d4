"""The trust-dynamics model (``trust-dynamics``): trust moved by what the participant sees,
read through the commands with a personal rate, and through reports with noise.

Per participant, two person-level latents shared by all robots and kept across trials: a
log-rate offset ``u ~ N(0, rate_sd²)`` (talkativeness: it multiplies every command hazard, so a
talkative person is not read as distrustful) and a personal baseline trust
``b ~ N(baseline_mean, baseline_sd²)``. Per robot ``j`` a latent trust ``g_j`` in [0, 1]:

- **start**: at the first trial, ``g_j ~ N(b + initial_offset, initial_sd²)`` (on the grid,
  normalised there): a person's trust at the start of their first game lies ``initial_offset``
  from their set point — people may start a game with robots they do not know below (or
  above) where their trust settles; ``initial_offset`` 0 (the default) is the model whose start
  is the set point itself;
- **between trials**: ``start_trial(gap=s)`` applies the relaxation below over the `s`
  seconds of real time between the filter's last information (the previous trial's end, or
  the report read at the start) and the trial's start, taken from the trials' timestamps
  (app.trust.design.TrialLog ``started_at``/``ended_at``); nothing is seen then, so nothing
  else moves trust; a gap of 0 (unknown times) is the model in which nothing happens between
  trials;
- **outcomes**: at each outcome of robot ``j`` the view shows (its messages ``comply``,
  ``refuse``, ``report``, ``repair``; a ``success`` or ``failure`` seen on the map,
  app.trust.outcomes) trust moves by the kind's gain ``a``: ``g ← g + a (1 − g)`` for ``a ≥ 0``
  (closing that share of the gap to 1), ``g ← g + a g`` for ``a < 0`` (of the gap to 0);
  one learned gain per kind, so losses and gains are asymmetric; with ``experience`` κ > 0 a
  robot's gains shrink as the person sees more of it, ``a / (1 + κ n)`` with ``n`` the outcomes
  of that robot seen before (each older one discounted by ``experience_memory`` ρ per outcome
  since: ``n ← ρ n + 1``), as in Beta-experience models where each outcome moves trust less
  the more evidence there is (κ = 0: constant gains);
- **idle drain**: a robot the view shows idle (heading for, or standing at, a building that
  needs nobody as far as the view tells: app.trust.outcomes.Exposure) for ``x`` s of a
  stretch loses trust at the learned rate ``drain`` per second, ``g ← g e^{−drain·x}``
  (closing ``1 − e^{−drain·x}`` of the gap to 0, as a negative gain does), applied at the
  stretch's end (the robot's next outcome or the window end), after its commands; ``drain``
  0 (the default, and every pilot without exposures) is the model without it;
- **relaxation**: at each window end, after ``dt`` s, ``g ← b + (g − b) e^{−dt/relax_time}``,
  plus a Gaussian diffusion of sd ``diffusion·√dt`` and, with probability
  ``1 − e^{−change_rate·dt}``, a sudden change to a uniform value;
- **commands**: the BREM hazard of docs/model.md with the latent trust and the offset,
  ``lambda_d = exp(theta · S_d + theta_trust · g_j + u)`` (statistics from the actual history);
  with a ``dispersion`` φ, each stretch of a robot's commands (from one outcome or window end
  to the next) has its hazard multiplied by a burst factor ``w ~ Gamma(φ, φ)`` (mean 1,
  variance 1/φ), integrated out: the stretch's ``N`` commands and integrated hazard ``μ(g, u)``
  give ``Γ(N + φ)/Γ(φ) · φ^φ/(φ + μ)^{N+φ}`` in place of the Poisson ``e^{−μ}``, so bursts of
  commands (people repeat themselves, talk in runs) are not read as sudden swings of trust;
  ``None`` is the Poisson hazard (φ → ∞); with a ``command_weight`` w in [0, 1] every
  stretch's factor is raised to the power w (a tempered likelihood: w = 0 reads trust from the
  outcomes and reports alone; app.trust.dynamics_fit.choose_command_weight picks w by the
  held-out reports);
- **reports** (after practice, probes): the 0–10 answer ÷ 10 is ``g + e``, ``e ~ N(0, report_sd²)``,
  rounded to the scale (the probability of its 0.05-wide bin).

The state (u, b, g_1, …, g_n) lives on a product grid: ``u`` and ``b`` at Gauss–Hermite nodes
of their normal laws (RATE_NODES, BASE_NODES), trust on GRID (21 points, step 0.05); a mapped
value between grid points is split linearly between its two neighbours, the diffusion is a
Gaussian kernel on the grid. On that grid the filter is exact: the posterior is the product of
the prior, the kernels and the likelihoods, and its normalisers sum to the marginal likelihood
``log p(data | params)`` (``log_evidence``), which the fit maximises (app.trust.dynamics_fit).

The filter turns events into a tape of operations (``Op``: a likelihood piece, a jump, a
relaxation, a report) and applies each at once; the fit replays a pilot's tape under other
parameters without recomputing the statistics.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal, overload

import numpy as np
from numpy.polynomial.hermite_e import hermegauss

from app.constants import ROBOTS
from app.trust.design import modelled_dyad
from app.trust.events import HUMAN, RelationalEvent, check_window_end
from app.trust.outcomes import OUTCOME_KINDS, Exposure, Outcome, outcome_kind
from app.trust.statistics import STATISTIC_NAMES, StatisticsTracker


def ndtr(x: np.ndarray) -> np.ndarray:
    """scipy.special.ndtr, imported on first use: the server imports this module (the export's
    codebook names its parameters) and most of its studies never filter with it, so its start
    does not pay for scipy.special's import (about 0.3 s)."""
    from scipy.special import ndtr as scipy_ndtr

    return scipy_ndtr(x)


def gammaln(x: np.ndarray | float) -> np.ndarray:
    """scipy.special.gammaln, imported on first use (see ``ndtr``)."""
    from scipy.special import gammaln as scipy_gammaln

    return scipy_gammaln(x)

MODEL_NAME = "trust-dynamics"
GRID = np.linspace(0.0, 1.0, 21)
STEP = float(GRID[1] - GRID[0])
RATE_NODES = 3
BASE_NODES = 3
#: a report's scale step (0-10 answers divided by 10): its bin is ± half of it
REPORT_STEP = 0.1

#: gains before any fit: positive closes that share of the gap to 1, negative of the gap to 0
DEFAULT_GAINS: dict[str, float] = {
    "success": 0.05,
    "failure": -0.25,
    "comply": 0.02,
    "refuse": -0.10,
    "report": 0.01,
    "repair": 0.03,
}
#: the paper's default-protocol coefficients with theta_trust -2: the starting point of a fit
DEFAULT_THETA: dict[str, float] = {
    "baseline_inquire": -2.0,
    "baseline_instruct": -2.0,
    "inertia": 0.0,
    "reciprocity": 0.0,
    "command": 0.0,
    "trust": -2.0,
}


@dataclass(frozen=True)
class DynamicsParams:
    """The trust-dynamics model's parameters (see the module docstring)."""

    theta: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_THETA))
    gains: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_GAINS))
    relax_time: float = 60.0
    diffusion: float = 0.01
    change_rate: float = 0.001
    initial_sd: float = 0.15
    report_sd: float = 0.12
    rate_sd: float = 0.3
    baseline_mean: float = 0.55
    baseline_sd: float = 0.15
    dispersion: float | None = None
    experience: float = 0.0
    experience_memory: float = 1.0
    command_weight: float = 1.0
    drain: float = 0.0
    initial_offset: float = 0.0

    def __post_init__(self) -> None:
        missing = [n for n in STATISTIC_NAMES if n not in self.theta]
        if missing:
            raise ValueError(f"theta: missing {missing}")
        unknown = [k for k in self.gains if k not in OUTCOME_KINDS]
        if unknown:
            raise ValueError(f"gains: unknown outcome kind(s) {unknown}; known {OUTCOME_KINDS}")
        for k, a in self.gains.items():
            if not -1.0 < float(a) < 1.0:
                raise ValueError(f"gain of {k} must be in (-1, 1), got {a}")
        for name in ("relax_time", "initial_sd", "report_sd", "baseline_sd"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("diffusion", "change_rate", "rate_sd", "drain"):
            if not float(getattr(self, name)) >= 0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)}")
        if not float(self.experience) >= 0:
            raise ValueError(f"experience must be non-negative, got {self.experience}")
        if not 0.0 < float(self.experience_memory) <= 1.0:
            raise ValueError(f"experience_memory must be in (0, 1], got {self.experience_memory}")
        if not 0.0 <= float(self.command_weight) <= 1.0:
            raise ValueError(f"command_weight must be in [0, 1], got {self.command_weight}")
        if self.dispersion is not None and not float(self.dispersion) > 0:
            raise ValueError(
                f"dispersion must be positive (or None: Poisson), got {self.dispersion}"
            )
        if not 0.0 <= self.baseline_mean <= 1.0:
            raise ValueError(f"baseline_mean must be in [0, 1], got {self.baseline_mean}")
        if not -1.0 <= float(self.initial_offset) <= 1.0:
            raise ValueError(f"initial_offset must be in [-1, 1], got {self.initial_offset}")

    def gain(self, kind: str) -> float:
        return float(self.gains.get(kind, DEFAULT_GAINS[kind]))

    def to_dict(self) -> dict[str, object]:
        return {
            "model": MODEL_NAME,
            "theta": {n: float(self.theta[n]) for n in STATISTIC_NAMES},
            "gains": {k: self.gain(k) for k in OUTCOME_KINDS},
            **{
                n: float(getattr(self, n))
                for n in (
                    "relax_time",
                    "diffusion",
                    "change_rate",
                    "initial_sd",
                    "report_sd",
                    "rate_sd",
                    "baseline_mean",
                    "baseline_sd",
                )
            },
            "dispersion": None if self.dispersion is None else float(self.dispersion),
            "experience": float(self.experience),
            "experience_memory": float(self.experience_memory),
            "command_weight": float(self.command_weight),
            "drain": float(self.drain),
            "initial_offset": float(self.initial_offset),
        }

    def flat(self) -> dict[str, float | None]:
        """The parameters by the fit's names (``DynamicsFit.estimate``'s; ``PARAMETER_NAMES``):
        theta's statistics, ``gain_<kind>`` per outcome kind, then the scalars in ``to_dict``
        order (``dispersion`` None: Poisson)."""
        out: dict[str, float | None] = {n: float(self.theta[n]) for n in STATISTIC_NAMES}
        out.update({f"gain_{k}": self.gain(k) for k in OUTCOME_KINDS})
        for name, value in self.to_dict().items():
            if name not in ("model", "theta", "gains"):
                out[name] = None if value is None else float(value)  # type: ignore[arg-type]
        return out

    @classmethod
    def from_flat(cls, values: Mapping[str, float | None]) -> DynamicsParams:
        """From ``flat``'s names (a study export's fits.csv: one participant's ``statistic``
        and ``theta``); a parameter not given keeps its default, an unknown name is refused."""
        unknown = sorted(set(values) - set(PARAMETER_NAMES))
        if unknown:
            raise ValueError(f"trust-dynamics parameters: unknown {unknown}")
        base = cls()
        theta = dict(base.theta)
        gains = {k: base.gain(k) for k in OUTCOME_KINDS}
        scalars: dict[str, object] = {}
        for name, value in values.items():
            if name in STATISTIC_NAMES:
                theta[name] = float(value)  # type: ignore[arg-type]  # None refused by float
            elif name.startswith("gain_"):
                gains[name[5:]] = float(value)  # type: ignore[arg-type]
            else:
                scalars[name] = None if value is None else float(value)
        return base.replace(theta=theta, gains=gains, **scalars)

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> DynamicsParams:
        """From ``to_dict`` (or a fit's ``params``); unknown keys are refused."""
        known = set(cls.__dataclass_fields__) | {"model"}
        extra = sorted(set(data) - known)
        if extra:
            raise ValueError(f"trust-dynamics parameters: unknown {extra}")
        kwargs = {k: v for k, v in data.items() if k != "model"}
        return cls(**kwargs)  # type: ignore[arg-type]  # keys checked against the fields above

    def replace(self, **changes: object) -> DynamicsParams:
        return replace(self, **changes)  # type: ignore[arg-type]  # dataclasses.replace checks the names


#: every parameter of the model by the fit's names (DynamicsParams.flat): a study export's
#: fits.csv has a row of each for a trust-dynamics grounding
PARAMETER_NAMES: tuple[str, ...] = tuple(DynamicsParams().flat())
#: where a fit's value of a parameter comes from (app.trust.dynamics_fit.DynamicsFit.source):
#: the fit, or the population value it was held at
PARAMETER_SOURCES: tuple[str, ...] = ("fit", "population")


# -- the grid kernels -------------------------------------------------------------------------
def interpolation_matrix(mapped: np.ndarray, grid: np.ndarray = GRID) -> np.ndarray:
    """Column j sends grid point j's mass to ``mapped[j]``, split between its two neighbours."""
    n = len(grid)
    x = np.clip(np.asarray(mapped, dtype=float), grid[0], grid[-1])
    pos = (x - grid[0]) / (grid[1] - grid[0])
    lo = np.minimum(np.floor(pos).astype(int), n - 2)
    w = pos - lo
    m = np.zeros((n, n))
    cols = np.arange(n)
    m[lo, cols] += 1.0 - w
    m[lo + 1, cols] += w
    return m


def smoothing_matrix(sd: float, grid: np.ndarray = GRID) -> np.ndarray:
    """A Gaussian step of sd `sd` on the grid, each column normalised (identity for sd ≈ 0)."""
    if sd < 1e-9:
        return np.eye(len(grid))
    d = grid[:, None] - grid[None, :]
    k = np.exp(-(d**2) / (2.0 * sd * sd))
    return k / k.sum(axis=0, keepdims=True)


def jump_kernel(gain: float, grid: np.ndarray = GRID) -> np.ndarray:
    """The kernel of an outcome with this signed gain."""
    mapped = grid + gain * (1.0 - grid) if gain >= 0 else grid + gain * grid
    return interpolation_matrix(mapped, grid)


@functools.lru_cache(maxsize=4096)
def _jump_kernel_t(gain: float) -> np.ndarray:
    """``jump_kernel(gain).T`` on GRID, read-only and cached: with experience every outcome has
    its own gain, but people of a study share the population's gains, so the gain of an n-th
    outcome of a kind recurs (the live server's filters share this cache)."""
    k = jump_kernel(gain).T.copy()
    k.flags.writeable = False
    return k


def jump_kernels_t(gains: np.ndarray, grid: np.ndarray = GRID) -> np.ndarray:
    """``jump_kernel(a).T`` for every gain of an array (shape ``gains.shape + (G, G)``)."""
    n = len(grid)
    a = np.asarray(gains, dtype=float)
    flat = a.reshape(-1, 1)
    mapped = np.where(flat >= 0, grid + flat * (1.0 - grid), grid + flat * grid)
    pos = (np.clip(mapped, grid[0], grid[-1]) - grid[0]) / (grid[1] - grid[0])
    lo = np.minimum(np.floor(pos).astype(np.int64), n - 2)
    w = pos - lo
    m = flat.shape[0]
    out = np.zeros(m * n * n)
    # row g of the transposed kernel k (where g's mass goes) starts at (k n + g) n in `out`
    at = (np.arange(m * n) * n).reshape(m, n) + lo
    out[at] = 1.0 - w
    out[at + 1] = w
    return out.reshape(*a.shape, n, n)


def experience_scale(params: DynamicsParams, seen: np.ndarray | float) -> np.ndarray | float:
    """The factor ``1 / (1 + κ n)`` of a gain after `seen` earlier outcomes of the robot, with
    ``n`` their discounted count ``(1 − ρ^seen) / (1 − ρ)`` (``seen`` when ρ = 1)."""
    kappa, rho = float(params.experience), float(params.experience_memory)
    if isinstance(seen, (int, float)):  # one outcome of the live filter: no numpy (cheaper)
        n_seen = seen if rho >= 1.0 else -math.expm1(math.log(rho) * seen) / (1 - rho)
        return 1.0 / (1.0 + kappa * n_seen)
    n = seen if rho >= 1.0 else -np.expm1(np.log(rho) * np.asarray(seen, dtype=float)) / (1 - rho)
    return 1.0 / (1.0 + kappa * n)


def drain_gain(params: DynamicsParams, seconds: float) -> float:
    """The negative gain of `seconds` seen idle: ``g + a g = g e^{−drain·seconds}``."""
    return float(math.expm1(-float(params.drain) * float(seconds)))


def initial_prior(params: DynamicsParams, b: np.ndarray, grid: np.ndarray = GRID) -> np.ndarray:
    """Per baseline node ``b[i]`` the prior of a first trial's trust on the grid (rows sum
    to 1): ``N(b + initial_offset, initial_sd²)`` at the grid points, normalised."""
    centre = np.asarray(b, dtype=float)[:, None] + float(params.initial_offset)
    prior = np.exp(-((grid[None, :] - centre) ** 2) / (2 * params.initial_sd**2))
    return prior / prior.sum(axis=1, keepdims=True)


def relax_kernel(
    params: DynamicsParams, b: float, dt: float, grid: np.ndarray = GRID
) -> np.ndarray:
    """``dt`` seconds of relaxation toward `b`, diffusion and sudden change."""
    keep = math.exp(-dt / params.relax_time)
    k = smoothing_matrix(params.diffusion * math.sqrt(dt), grid) @ interpolation_matrix(
        b + (grid - b) * keep, grid
    )
    c = -math.expm1(-params.change_rate * dt)
    return (1.0 - c) * k + c / len(grid)


def report_likelihood(y: float, sd: float, grid: np.ndarray = GRID) -> np.ndarray:
    """P(answer `y` | trust g) on the grid: the normal mass of y's bin (ends open)."""
    if not 0.0 <= y <= 1.0:
        raise ValueError(f"a reported trust must be in [0, 1], got {y}")
    half = REPORT_STEP / 2
    hi = np.inf if y + half >= 1.0 else y + half
    lo = -np.inf if y - half <= 0.0 else y - half
    p = ndtr((hi - grid) / sd) - ndtr((lo - grid) / sd)
    return np.maximum(p, 1e-300)


@overload
def command_log_factor(
    n_cmd: float, lam: float, tg_u: np.ndarray, eu_etg: np.ndarray, dispersion: float | None
) -> tuple[np.ndarray, float]: ...
@overload
def command_log_factor(
    n_cmd: np.ndarray,
    lam: np.ndarray,
    tg_u: np.ndarray,
    eu_etg: np.ndarray,
    dispersion: float | None,
) -> tuple[np.ndarray, np.ndarray]: ...
def command_log_factor(
    n_cmd: float | np.ndarray,
    lam: float | np.ndarray,
    tg_u: np.ndarray,
    eu_etg: np.ndarray,
    dispersion: float | None,
) -> tuple[np.ndarray, float | np.ndarray]:
    """The part of a stretch's command likelihood that depends on the state (u, g), and its
    constant: with ``mu = lam · e^{theta_t g + u}`` the Poisson ``N (theta_t g + u) − mu``, or
    with dispersion φ ``N (theta_t g + u) − (N + φ) log(φ + mu)`` and the constant
    ``log Γ(N + φ) − log Γ(φ) + φ log φ``. Array arguments broadcast (the fit's batch)."""
    if dispersion is None:
        return n_cmd * tg_u - lam * eu_etg, 0.0 * n_cmd
    phi = float(dispersion)
    log_f = n_cmd * tg_u - (n_cmd + phi) * np.log(phi + lam * eu_etg)
    return log_f, gammaln(n_cmd + phi) - gammaln(phi) + phi * math.log(phi)


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


#: the Gauss–Hermite nodes and normalised weights of the rate offset u and of the baseline b,
#: computed once (every filter and every evaluation of a fit's objective needs them)
_XU, _WU = hermegauss(RATE_NODES)
_XB, _WB = hermegauss(BASE_NODES)
_XU, _XB = _read_only(_XU), _read_only(_XB)
_WU, _WB = _read_only(_WU / _WU.sum()), _read_only(_WB / _WB.sum())


def person_nodes(params: DynamicsParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(u nodes, their weights, b nodes, their weights): Gauss–Hermite for the normal laws
    (the weights are shared read-only arrays)."""
    u = params.rate_sd * _XU
    b = np.clip(params.baseline_mean + params.baseline_sd * _XB, 0.0, 1.0)
    return u, _WU, b, _WB


# -- the tape ----------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Op:
    """One step of the filter: ``lik`` (robot r's commands over a stretch: per type its count
    and its integrated hazard without the baseline, and the summed linear predictors of its
    commands without the baseline), ``drain`` (robot r seen idle for `value` s of the
    stretch), ``jump`` (an outcome of robot r), ``relax`` (dt s),
    ``report`` (robot r's answer y), ``start`` (a trial start without carried-over state)."""

    kind: str
    robot: int = -1
    counts: tuple[float, float] = (0.0, 0.0)
    hazard: tuple[float, float] = (0.0, 0.0)
    eta: float = 0.0
    value: float = 0.0
    outcome: str = ""


class DynamicsCore:
    """The grid state and the operations on it, for fixed parameters.

    Given the person (u, b) the robots are independent (each robot's outcomes, commands and
    reports depend only on its own trust, the offset and the baseline), so the joint posterior
    is kept exactly as ``p(u, b | data) · prod_j p(g_j | u, b, data_j)``: per robot an array
    ``alpha[j][u, b, g]`` normalised over g, with its log normaliser ``scale[j][u, b]``; the
    person's weight is ``prior(u, b) · prod_j exp(scale[j][u, b])``.
    """

    def __init__(self, params: DynamicsParams, n_robots: int) -> None:
        self.params = params
        self.n = n_robots
        self.u, self.wu, self.b, self.wb = person_nodes(params)
        th = params.theta
        self.beta = (float(th["baseline_inquire"]), float(th["baseline_instruct"]))
        self.exp_beta = (math.exp(self.beta[0]), math.exp(self.beta[1]))
        self.tg = float(th["trust"]) * GRID
        self.etg = np.exp(self.tg)
        self.eu = np.exp(self.u)
        self._eu_etg = np.multiply.outer(self.eu, self.etg)  # (U, G)
        self._tg_u = self.tg[None, :] + self.u[:, None]  # (U, G)
        self._relax: dict[float, np.ndarray] = {}
        self._ones_g = np.ones(len(GRID))
        self.alpha: list[np.ndarray] | None = None  # per robot (U, B, G), rows sum to 1
        self.scale: list[np.ndarray] = []  # per robot (U, B): log normalisers
        self.log_prior = np.log(np.multiply.outer(self.wu, self.wb))
        self.constant = 0.0  # the likelihood's terms that do not depend on the state
        self.seen = [0] * n_robots  # outcomes of each robot this person has seen

    @functools.cached_property
    def _jumps_t(self) -> dict[str, np.ndarray]:
        """Per outcome kind its jump kernel, transposed (without experience: with it each
        outcome's gain is its own); made on first use."""
        return {k: jump_kernel(self.params.gain(k)).T.copy() for k in OUTCOME_KINDS}

    @property
    def started(self) -> bool:
        return self.alpha is not None

    def _log_person(self) -> np.ndarray:
        total = self.log_prior.copy()
        for sc in self.scale:
            total += sc
        return total

    @property
    def log_evidence(self) -> float:
        """log p(all data so far | params)."""
        if self.alpha is None:
            return 0.0
        lp = self._log_person()
        top = float(lp.max())
        return top + math.log(float(np.exp(lp - top).sum())) + self.constant

    def person_weights(self) -> np.ndarray:
        lp = self._log_person()
        w = np.exp(lp - lp.max())
        return w / w.sum()

    def start(self) -> None:
        """A fresh person: the prior over (u, b, g)."""
        prior_g = initial_prior(self.params, self.b)  # (B, G)
        shape = (RATE_NODES, BASE_NODES, len(GRID))
        self.alpha = [np.array(np.broadcast_to(prior_g, shape)) for _ in range(self.n)]
        self.scale = [np.zeros(shape[:2]) for _ in range(self.n)]
        self.constant = 0.0
        self.seen = [0] * self.n

    def apply(self, op: Op) -> None:
        if op.kind == "lik":
            self.likelihood(op.robot, op.counts, op.hazard, op.eta)
        elif op.kind == "drain":
            self.drain(op.robot, op.value)
        elif op.kind == "jump":
            self.jump(op.robot, op.outcome)
        elif op.kind == "relax":
            self.relax(op.value)
        elif op.kind == "report":
            self.report(op.robot, op.value)
        elif op.kind == "start":
            self.start()
        else:  # pragma: no cover - the tape is built here
            raise ValueError(op.kind)

    def _multiply(self, r: int, factor: np.ndarray, log_top: np.ndarray | None = None) -> None:
        """alpha[r] *= factor (broadcast to (U, B, G)), rows renormalised into scale[r] (plus
        `log_top` (U,), the log of a scale taken out of the factor's rows)."""
        assert self.alpha is not None
        a = self.alpha[r]
        a *= factor
        total = np.dot(a, self._ones_g)  # (U, B): the rows' sums (a dot is cheaper than sum here)
        if not total.min() > 0:
            raise FloatingPointError("the trust-dynamics posterior vanished (data impossible?)")
        a /= total[:, :, None]
        log_total = np.log(total)
        if log_top is not None:
            log_total += log_top[:, None]
        self.scale[r] += log_total

    def likelihood(
        self, r: int, counts: Sequence[float], hazard: Sequence[float], eta: float
    ) -> None:
        n_cmd = counts[0] + counts[1]
        lam = self.exp_beta[0] * hazard[0] + self.exp_beta[1] * hazard[1]
        w = float(self.params.command_weight)
        if (n_cmd == 0 and lam == 0) or w == 0.0:
            return
        # log f[u, g] = N (theta_t g + u) + sum_k N_k beta_k + eta − Lambda e^{theta_t g} e^u
        phi = self.params.dispersion
        log_f, extra = command_log_factor(n_cmd, lam, self._tg_u, self._eu_etg, phi)
        if w != 1.0:  # the tempered likelihood: each stretch's factor to the power w
            log_f = w * log_f
        self.constant += w * (extra + counts[0] * self.beta[0] + counts[1] * self.beta[1] + eta)
        # each rate offset's row scaled by its own top (into its normaliser): no row under- or
        # overflows, whatever the coefficients
        top = np.maximum.reduce(log_f, axis=1)  # (U,)
        log_f -= top[:, None]
        self._multiply(r, np.exp(log_f, out=log_f)[:, None, :], top)

    def jump(self, r: int, kind: str) -> None:
        assert self.alpha is not None
        if self.params.experience > 0:
            gain = self.params.gain(kind) * float(experience_scale(self.params, self.seen[r]))
            self.alpha[r] = self.alpha[r] @ _jump_kernel_t(gain)  # mass is kept
        else:
            self.alpha[r] = self.alpha[r] @ self._jumps_t[kind]
        self.seen[r] += 1

    def drain(self, r: int, seconds: float) -> None:
        """Robot r seen idle for `seconds`: ``g ← g e^{−drain·seconds}`` (mass kept)."""
        assert self.alpha is not None
        a = drain_gain(self.params, seconds)
        if a != 0.0:
            self.alpha[r] = self.alpha[r] @ _jump_kernel_t(a)

    def relax(self, dt: float) -> None:
        assert self.alpha is not None
        if dt <= 0:
            return
        bank = self._relax.get(dt)
        if bank is None:  # (B, G, G), transposed: row vector @ kernel.T
            bank = np.stack([relax_kernel(self.params, float(b), dt).T for b in self.b])
            if len(self._relax) < 64:
                self._relax[dt] = bank
        for r in range(self.n):
            self.alpha[r] = np.matmul(self.alpha[r][:, :, None, :], bank)[:, :, 0, :]

    def report(self, r: int, y: float) -> None:
        self._multiply(r, report_likelihood(float(y), self.params.report_sd))

    def marginal(self, r: int, weights: np.ndarray | None = None) -> np.ndarray:
        """Robot r's trust posterior over the grid (`weights`: `person_weights()` if known)."""
        assert self.alpha is not None
        w = self.person_weights() if weights is None else weights
        a = self.alpha[r]
        m = w.reshape(-1) @ a.reshape(-1, a.shape[-1])
        return m / m.sum()

    def person(self) -> dict[str, float]:
        """Posterior means of the person's rate offset and baseline."""
        w = self.person_weights()
        return {
            "rate_offset": float(w.sum(axis=1) @ self.u),
            "baseline": float(w.sum(axis=0) @ self.b),
        }


# -- the band ----------------------------------------------------------------------------------
def continuous_quantile(posterior: np.ndarray, q: float, grid: np.ndarray = GRID) -> float:
    """Quantile `q` of the law that spreads each grid point's mass evenly over its cell
    (± half a step, cut at 0 and 1)."""
    edges = np.concatenate(([grid[0]], (grid[:-1] + grid[1:]) / 2, [grid[-1]]))
    cdf = np.concatenate(([0.0], np.cumsum(posterior)))
    cdf /= cdf[-1]
    i = int(np.searchsorted(cdf, q, side="left"))
    i = min(max(i, 1), len(edges) - 1)
    lo_c, hi_c = cdf[i - 1], cdf[i]
    if hi_c <= lo_c:
        return float(edges[i])
    return float(edges[i - 1] + (q - lo_c) / (hi_c - lo_c) * (edges[i] - edges[i - 1]))


def to_coarse(posterior: np.ndarray, grid: np.ndarray = GRID, coarse: int = 11) -> np.ndarray:
    """The posterior on the paper's 11-point grid (mass split linearly: the mean is kept)."""
    return _coarse_matrix(grid, np.linspace(0.0, 1.0, coarse)) @ posterior


def _coarse_matrix(grid: np.ndarray, target: np.ndarray) -> np.ndarray:
    pos = grid * (len(target) - 1)
    lo = np.minimum(np.floor(pos + 1e-12).astype(int), len(target) - 2)
    w = np.clip(pos - lo, 0.0, 1.0)
    m = np.zeros((len(target), len(grid)))
    m[lo, np.arange(len(grid))] += 1.0 - w
    m[lo + 1, np.arange(len(grid))] += w
    return m


# -- the live filter ---------------------------------------------------------------------------
@dataclass(slots=True)
class DynamicsResult:
    """The filter's output for one robot at a window end."""

    trial: str
    window: int
    start: float
    end: float
    robot: str
    posterior: np.ndarray  # on GRID (21 points)
    trust_level: float
    trust_mean: float
    n_events: int

    @property
    def band(self) -> tuple[float, float]:
        """The central 80% band (quantiles 0.1 and 0.9 of the cell-spread posterior)."""
        return continuous_quantile(self.posterior, 0.1), continuous_quantile(self.posterior, 0.9)

    @property
    def posterior11(self) -> np.ndarray:
        return to_coarse(self.posterior)


class DynamicsFilter:
    """The trust-dynamics filter, fed one event (and outcome) at a time.

    ``start_trial`` (with the reported trust after practice `g0`, read as a report, for the first
    trial of a person), ``add`` every relational event in log order, ``add_outcome`` every
    success/failure the view showed, ``add_exposure`` every stretch it showed a robot idle,
    ``end_window(t_k)``, ``end_trial(end)``, and ``observe_report`` for a probe answered
    between trials. The person (rate offset, baseline)
    and the trust carry over between trials unless ``carry_over=False``. With ``record`` the
    operations are kept in ``tape`` (the fit replays them).
    """

    def __init__(
        self,
        params: DynamicsParams,
        robots: Sequence[str] = ROBOTS,
        *,
        human: str = HUMAN,
        memory: float = 30.0,
        carry_over: bool = True,
        record: bool = False,
    ) -> None:
        self.params = params
        self.robots = tuple(robots)
        self.human = human
        self.memory = float(memory)
        self.carry_over = carry_over
        self.core = DynamicsCore(params, len(self.robots))
        self._index = {r: i for i, r in enumerate(self.robots)}
        theta = params.theta
        # the linear predictors without the baselines (they enter per type in the core)
        self._theta_endo = [0.0, 0.0] + [float(theta[n]) for n in STATISTIC_NAMES[2:5]]
        self.tape: list[Op] | None = [] if record else None
        self._tracker: StatisticsTracker | None = None
        self._open = False
        self.trial = ""
        self._n_window = 0
        self._window_start = self._last = 0.0
        n = len(self.robots)
        self._counts = [[0.0, 0.0] for _ in range(n)]
        self._haz_acc = [[0.0, 0.0] for _ in range(n)]
        self._eta_acc = [0.0] * n
        self._n_events = [0] * n
        self._idle = [0.0] * n  # s each robot was seen idle in its current stretch
        self._haz = [0.0] * (2 * n)
        self._eta = [0.0] * (2 * n)

    @property
    def log_evidence(self) -> float:
        """log p(everything observed so far | params): the marginal likelihood."""
        return self.core.log_evidence

    def _do(self, op: Op) -> None:
        if self.tape is not None:
            self.tape.append(op)
        self.core.apply(op)

    def _jump(self, r: int, kind: str) -> None:
        if self.tape is not None:
            self.tape.append(Op("jump", r, outcome=kind))
        self.core.jump(r, kind)

    def start_trial(
        self,
        trial: str = "1",
        start: float = 0.0,
        g0: Mapping[str, float] | None = None,
        gap: float = 0.0,
    ) -> list[DynamicsResult]:
        """Begin a trial: fresh (the person's prior, then `g0` read as a report) for the first
        trial or without carry-over, else from the carried state; then `gap` seconds of
        relaxation (the real time since the filter's last information: the previous trial's
        end, or the report `g0`), before the trial's first window."""
        if not math.isfinite(gap) or gap < 0:
            raise ValueError(f"the gap before a trial must be a finite s >= 0, got {gap}")
        if not self.core.started or not self.carry_over:
            self._do(Op("start"))
            if g0:
                for r, robot in enumerate(self.robots):
                    if robot in g0:
                        self._do(Op("report", r, value=float(g0[robot])))
        if gap > 0:
            self._do(Op("relax", value=float(gap)))
        self._tracker = StatisticsTracker(self.robots, human=self.human, memory=self.memory)
        self.trial = trial
        self._n_window = 0
        self._window_start = self._last = float(start)
        self._refresh()
        self._open = True
        return self._results(self._window_start, self._window_start)

    def _refresh(self) -> None:
        assert self._tracker is not None
        eta = self._tracker.linear_predictors(self._theta_endo)
        self._eta = eta
        self._haz = [math.exp(x) for x in eta]

    def _advance(self, t: float) -> None:
        dt = t - self._last
        if dt > 0:
            for r, acc in enumerate(self._haz_acc):
                acc[0] += dt * self._haz[2 * r]
                acc[1] += dt * self._haz[2 * r + 1]
            self._last = t

    def _flush(self, r: int) -> None:
        c, h = self._counts[r], self._haz_acc[r]
        if c[0] or c[1] or h[0] or h[1]:
            if self.tape is not None:
                self.tape.append(Op("lik", r, (c[0], c[1]), (h[0], h[1]), self._eta_acc[r]))
            self.core.likelihood(r, c, h, self._eta_acc[r])
        self._counts[r] = [0.0, 0.0]
        self._haz_acc[r] = [0.0, 0.0]
        self._eta_acc[r] = 0.0
        if self._idle[r] > 0:
            if self.tape is not None:
                self.tape.append(Op("drain", r, value=self._idle[r]))
            self.core.drain(r, self._idle[r])
            self._idle[r] = 0.0

    def _check_time(self, t: float) -> None:
        if not self._open or self._tracker is None:
            raise RuntimeError("add() outside a trial: call start_trial() first")
        if t < self._last or (t == self._window_start and self._n_window > 0):
            raise ValueError(
                f"event at {t} comes after the filter has passed {self._last} "
                "(add in time order, before the window it falls in is closed)"
            )

    def add(self, event: RelationalEvent) -> None:
        """One relational event of the current trial, in log order."""
        self._check_time(event.time)
        assert self._tracker is not None
        self._advance(event.time)
        d = modelled_dyad(event, self._tracker)
        if d >= 0:
            r = d // 2
            self._counts[r][d % 2] += 1.0
            self._eta_acc[r] += self._eta[d]
            self._n_events[r] += 1
        self._tracker.add(event)
        kind = outcome_kind(event, self.human)
        if kind is not None and event.sender in self._index:
            r = self._index[event.sender]
            self._flush(r)
            self._jump(r, kind)
        self._refresh()

    def add_outcome(self, outcome: Outcome) -> None:
        """A success or failure the view showed (not a message)."""
        self._check_time(outcome.time)
        if outcome.robot not in self._index:
            return
        self._advance(outcome.time)
        r = self._index[outcome.robot]
        self._flush(r)
        self._jump(r, outcome.kind)

    def add_exposure(self, exposure: Exposure) -> None:
        """`exposure.seconds` of the stretch up to `exposure.time` the view showed the robot
        idle: its drain is applied at the stretch's end (its next outcome or the window end)."""
        self._check_time(exposure.time)
        if exposure.robot not in self._index:
            return
        self._advance(exposure.time)
        self._idle[self._index[exposure.robot]] += float(exposure.seconds)

    def end_window(self, time: float) -> list[DynamicsResult]:
        if not self._open:
            raise RuntimeError("end_window() outside a trial: call start_trial() first")
        check_window_end(time, self._window_start, self._last)
        self._advance(time)
        for r in range(len(self.robots)):
            self._flush(r)
        self._do(Op("relax", value=time - self._window_start))
        self._n_window += 1
        out = self._results(self._window_start, time)
        self._window_start = time
        self._n_events = [0] * len(self.robots)
        return out

    def end_trial(self, time: float) -> list[DynamicsResult]:
        out = self.end_window(time) if time > self._window_start else []
        self._open = False
        return out

    def observe_report(self, reported: Mapping[str, float]) -> None:
        """A trust report (a probe) between trials: each robot's answer as an observation."""
        if self._open:
            raise RuntimeError("observe_report() between trials: after end_trial()")
        if not self.core.started:
            self._do(Op("start"))
        for r, robot in enumerate(self.robots):
            if robot in reported:
                self._do(Op("report", r, value=float(reported[robot])))

    def _results(self, start: float, end: float) -> list[DynamicsResult]:
        out = []
        weights = self.core.person_weights()
        for r, robot in enumerate(self.robots):
            post = self.core.marginal(r, weights)
            mean = float(post @ GRID)
            out.append(
                DynamicsResult(
                    self.trial,
                    self._n_window,
                    start,
                    end,
                    robot,
                    post,
                    mean,
                    mean,
                    self._n_events[r],
                )
            )
        return out

    def person(self) -> dict[str, float]:
        """The person's posterior rate offset and baseline (shrunk toward the population)."""
        return self.core.person()


class DynamicsMixture:
    """The trust-dynamics filter averaged over a set of parameter points (Bayesian model
    averaging over the population parameters, for one person).

    The parameters are uncertain after a pilot (app.trust.dynamics_fit.ParameterLaplace); with
    a prior that puts mass ``π_k`` on each of the points ``θ_k`` (e.g. draws from the fit's
    Laplace approximation, each 1/K) the posterior of the person's trust is exactly the mixture
    ``Σ_k w_k p(g | data, θ_k)`` with ``w_k ∝ π_k p(data | θ_k)``: one ``DynamicsFilter`` per
    point, each exact on its grid, weighted by its own marginal likelihood of this person's
    data so far (``log_evidence``). The same interface as ``DynamicsFilter``; ``K`` points cost
    ``K`` filters."""

    def __init__(
        self,
        points: Sequence[DynamicsParams],
        robots: Sequence[str] = ROBOTS,
        *,
        weights: Sequence[float] | None = None,
        human: str = HUMAN,
        memory: float = 30.0,
        carry_over: bool = True,
    ) -> None:
        if not points:
            raise ValueError("a mixture needs at least one parameter point")
        prior = np.ones(len(points)) if weights is None else np.asarray(weights, dtype=float)
        if prior.shape != (len(points),) or not (prior >= 0).all() or not prior.sum() > 0:
            raise ValueError("weights: one non-negative weight per point, not all 0")
        with np.errstate(divide="ignore"):
            self.log_prior = np.log(prior / prior.sum())
        self.robots = tuple(robots)
        self.filters = [
            DynamicsFilter(p, self.robots, human=human, memory=memory, carry_over=carry_over)
            for p in points
        ]

    @property
    def params(self) -> DynamicsParams:
        return self.filters[0].params

    @property
    def log_evidence(self) -> float:
        """log p(everything observed so far) under the mixture prior over the points."""
        lp = self.log_prior + np.array([f.log_evidence for f in self.filters])
        top = float(lp.max())
        return top + math.log(float(np.exp(lp - top).sum()))

    def point_weights(self) -> np.ndarray:
        """Each point's posterior weight given this person's data so far."""
        lp = self.log_prior + np.array([f.log_evidence for f in self.filters])
        w = np.exp(lp - lp.max())
        return w / w.sum()

    def _mix(self, per_point: Sequence[list[DynamicsResult]]) -> list[DynamicsResult]:
        w = self.point_weights()
        out = []
        for r, first in enumerate(per_point[0]):
            post = sum(wk * res[r].posterior for wk, res in zip(w, per_point, strict=True))
            post = np.asarray(post) / float(np.sum(post))
            mean = float(post @ GRID)
            out.append(replace(first, posterior=post, trust_level=mean, trust_mean=mean))
        return out

    def start_trial(
        self,
        trial: str = "1",
        start: float = 0.0,
        g0: Mapping[str, float] | None = None,
        gap: float = 0.0,
    ) -> list[DynamicsResult]:
        return self._mix([f.start_trial(trial, start, g0, gap) for f in self.filters])

    def add(self, event: RelationalEvent) -> None:
        for f in self.filters:
            f.add(event)

    def add_outcome(self, outcome: Outcome) -> None:
        for f in self.filters:
            f.add_outcome(outcome)

    def add_exposure(self, exposure: Exposure) -> None:
        for f in self.filters:
            f.add_exposure(exposure)

    def end_window(self, time: float) -> list[DynamicsResult]:
        return self._mix([f.end_window(time) for f in self.filters])

    def end_trial(self, time: float) -> list[DynamicsResult]:
        out = [f.end_trial(time) for f in self.filters]
        return self._mix(out) if out[0] else []

    def observe_report(self, reported: Mapping[str, float]) -> None:
        for f in self.filters:
            f.observe_report(reported)


def replay(params: DynamicsParams, tapes: Sequence[Sequence[Op]], n_robots: int) -> float:
    """The summed marginal log likelihood of independent people's tapes under `params`."""
    total = 0.0
    for tape in tapes:
        core = DynamicsCore(params, n_robots)
        for op in tape:
            core.apply(op)
        total += core.log_evidence
    return total


__all__ = [
    "BASE_NODES",
    "DEFAULT_GAINS",
    "GRID",
    "MODEL_NAME",
    "PARAMETER_NAMES",
    "PARAMETER_SOURCES",
    "RATE_NODES",
    "DynamicsCore",
    "DynamicsFilter",
    "DynamicsMixture",
    "DynamicsParams",
    "DynamicsResult",
    "Op",
    "continuous_quantile",
    "drain_gain",
    "initial_prior",
    "jump_kernel",
    "relax_kernel",
    "replay",
    "report_likelihood",
]


# -- many people at once (the fit) -------------------------------------------------------------
_PHASE = {"lik": 0, "drain": 1, "jump": 2, "relax": 3, "report": 4}


class TapeBatch:
    """Many people's tapes replayed together: the same operations as ``DynamicsCore``, with
    every person's state in one array and one numpy operation per kind and step.

    Each tape must start with ``start`` and hold no other ``start`` (one person carried across
    their trials). Ops of one person are packed into steps in the core's order within a step
    (likelihood, drain, jump, relaxation, report; ops on different robots commute), so a step applies
    each kind once for all people. ``log_evidence(params)`` equals the sum of the people's
    ``DynamicsCore`` evidences (a test).
    """

    def __init__(self, tapes: Sequence[Sequence[Op]], n_robots: int) -> None:
        self.n_people = len(tapes)
        self.n = n_robots
        steps: list[list[dict]] = []  # per person, per step: {(phase, robot): op}
        for tape in tapes:
            if not tape or tape[0].kind != "start" or any(op.kind == "start" for op in tape[1:]):
                raise ValueError("each tape must start with 'start' and hold no other")
            mine: list[dict] = []
            cur: dict = {}
            last = [-1] * n_robots
            for op in tape[1:]:
                phase = _PHASE[op.kind]
                robots = range(n_robots) if op.kind == "relax" else (op.robot,)
                fits = all(last[r] < phase for r in robots)
                if not fits:
                    mine.append(cur)
                    cur, last = {}, [-1] * n_robots
                for r in robots:
                    last[r] = phase
                cur[(phase, -1 if op.kind == "relax" else op.robot)] = op
            if cur:
                mine.append(cur)
            steps.append(mine)
        n_steps = max((len(s) for s in steps), default=0)
        p, r = self.n_people, n_robots
        self.counts = np.zeros((n_steps, p, r, 2))
        self.hazard = np.zeros((n_steps, p, r, 2))
        self.eta = np.zeros((n_steps, p))
        self.jump = np.full((n_steps, p, r), len(OUTCOME_KINDS), dtype=np.int64)  # identity
        self.relax_dt = np.zeros((n_steps, p))
        self.report = np.full((n_steps, p, r), np.nan)
        self.seen = np.zeros((n_steps, p, r))  # a jump's count of earlier jumps of its robot
        self.idle = np.zeros((n_steps, p, r))  # a drain's seconds seen idle
        for i, mine in enumerate(steps):
            seen = [0] * r
            for s, cur in enumerate(mine):
                for (phase, robot), op in cur.items():
                    if phase == 0:
                        self.counts[s, i, robot] = op.counts
                        self.hazard[s, i, robot] = op.hazard
                        self.eta[s, i] += op.eta
                    elif phase == 1:
                        self.idle[s, i, robot] = op.value
                    elif phase == 2:
                        self.jump[s, i, robot] = OUTCOME_KINDS.index(op.outcome)
                        self.seen[s, i, robot] = seen[robot]
                        seen[robot] += 1
                    elif phase == 3:
                        self.relax_dt[s, i] = op.value
                    else:
                        self.report[s, i, robot] = op.value
        self.has = {
            "lik": (self.counts.sum(axis=(1, 2, 3)) + self.hazard.sum(axis=(1, 2, 3))) > 0,
            "drain": (self.idle > 0).any(axis=(1, 2)),
            "jump": (self.jump != len(OUTCOME_KINDS)).any(axis=(1, 2)),
            "relax": (self.relax_dt > 0).any(axis=1),
            "report": ~np.isnan(self.report).all(axis=(1, 2)),
        }
        self.dts = sorted({float(x) for x in self.relax_dt.ravel() if x > 0})
        dt_index = {dt: k for k, dt in enumerate(self.dts)}
        self.relax_index = np.full(self.relax_dt.shape, len(self.dts), dtype=np.int64)
        for (s, i), dt in np.ndenumerate(self.relax_dt):
            if dt > 0:
                self.relax_index[s, i] = dt_index[float(dt)]
        self.n_steps = n_steps
        self._relax_memo: dict[tuple[float, float, float, bytes], np.ndarray] = {}

    def _relax_bank(self, params: DynamicsParams, b: np.ndarray) -> np.ndarray:
        """Per relaxation length of the tapes (and the identity last) and baseline node, the
        transposed relaxation kernel. The last two banks are kept: a finite-difference step
        of a parameter the kernels do not depend on (most of the fit's) reuses its point's."""
        key = (params.relax_time, params.diffusion, params.change_rate, b.tobytes())
        bank = self._relax_memo.get(key)
        if bank is None:
            g = len(GRID)
            bank = np.stack(
                [np.stack([relax_kernel(params, float(x), dt).T for x in b]) for dt in self.dts]
                + [np.broadcast_to(np.eye(g), (BASE_NODES, g, g))]
            )
            bank.flags.writeable = False
            if len(self._relax_memo) >= 2:
                del self._relax_memo[next(iter(self._relax_memo))]
            self._relax_memo[key] = bank
        return bank

    @overload
    def log_evidence(self, params: DynamicsParams, per_person: Literal[False] = False) -> float: ...
    @overload
    def log_evidence(self, params: DynamicsParams, per_person: Literal[True]) -> np.ndarray: ...
    def log_evidence(self, params: DynamicsParams, per_person: bool = False) -> float | np.ndarray:
        core = DynamicsCore(params, self.n)  # its kernels and nodes
        g = len(GRID)
        p, r = self.n_people, self.n
        prior_g = initial_prior(params, core.b)
        alpha = np.array(np.broadcast_to(prior_g, (p, r, RATE_NODES, BASE_NODES, g)))
        scale = np.zeros((p, r, RATE_NODES, BASE_NODES))
        constant = np.zeros(p)
        kind_gains = np.array([params.gain(k) for k in OUTCOME_KINDS] + [0.0])
        jumps: np.ndarray | None = None
        relax = self._relax_bank(params, core.b)  # (n_dt + 1, B, G, G)
        beta = np.array(core.beta)
        exp_beta = np.array(core.exp_beta)
        sd = params.report_sd
        half = REPORT_STEP / 2
        w = float(params.command_weight)
        for s in range(self.n_steps):
            if self.has["lik"][s] and w > 0.0:
                c = self.counts[s]
                n_cmd = c.sum(axis=2)
                lam = self.hazard[s] @ exp_beta
                log_f, extra = command_log_factor(
                    n_cmd[:, :, None, None],
                    lam[:, :, None, None],
                    core._tg_u,
                    core._eu_etg,
                    params.dispersion,
                )  # (P, R, U, G)
                if w != 1.0:
                    log_f = w * log_f
                    extra = w * extra
                top = log_f.max(axis=3)  # (P, R, U): per rate offset, as the core does
                f = np.exp(log_f - top[..., None])
                alpha *= f[:, :, :, None, :]
                tot = alpha.sum(axis=4)
                alpha /= tot[..., None]
                scale += np.log(tot) + top[..., None]
                if params.dispersion is not None:  # (a robot without a stretch: top + extra = 0)
                    constant += extra[:, :, 0, 0].sum(axis=1)
                constant += w * ((c @ beta).sum(axis=1) + self.eta[s])
            if self.has["drain"][s] and params.drain > 0:
                k = jump_kernels_t(np.expm1(-float(params.drain) * self.idle[s]))  # (P, R, G, G)
                alpha = (alpha.reshape(p, r, -1, g) @ k).reshape(alpha.shape)
            if self.has["jump"][s]:
                if params.experience > 0:  # each jump's gain scaled by its robot's experience
                    a = kind_gains[self.jump[s]] * experience_scale(params, self.seen[s])
                    k = jump_kernels_t(a)  # (P, R, G, G)
                else:
                    if jumps is None:  # the kinds' kernels (+ the identity): made once
                        jumps = np.stack([core._jumps_t[k] for k in OUTCOME_KINDS] + [np.eye(g)])
                    k = jumps[self.jump[s]]
                alpha = (alpha.reshape(p, r, -1, g) @ k).reshape(alpha.shape)
            if self.has["relax"][s]:
                k = relax[self.relax_index[s]]  # (P, B, G, G)
                moved = alpha.transpose(0, 3, 1, 2, 4).reshape(p, BASE_NODES, -1, g) @ k
                alpha = moved.reshape(p, BASE_NODES, r, RATE_NODES, g).transpose(0, 2, 3, 1, 4)
            if self.has["report"][s]:
                y = self.report[s]
                mask = ~np.isnan(y)
                yy = np.where(mask, y, 0.5)
                hi = np.where(yy + half >= 1.0, np.inf, yy + half)
                lo = np.where(yy - half <= 0.0, -np.inf, yy - half)
                lik = ndtr((hi[..., None] - GRID) / sd) - ndtr((lo[..., None] - GRID) / sd)
                lik = np.where(mask[..., None], np.maximum(lik, 1e-300), 1.0)
                alpha *= lik[:, :, None, None, :]
                tot = alpha.sum(axis=4)
                alpha /= tot[..., None]
                scale += np.log(tot)
        lp = core.log_prior[None] + scale.sum(axis=1)  # (P, U, B)
        top = lp.max(axis=(1, 2))
        ev = top + np.log(np.exp(lp - top[:, None, None]).sum(axis=(1, 2))) + constant
        return ev if per_person else float(ev.sum())
