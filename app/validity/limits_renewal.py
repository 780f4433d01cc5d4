"""The limit of the ``renewal`` generator: its exact posterior (the table's ``limit (exact
posterior)`` row), by enumerating the fault and the resent instructions over a fine grid of the
initial trust.

The ``renewal`` generator (app.validity.generators.experience_participant) draws the initial
trust of R1 ~ U(0.65, 0.9) and of R2 ~ U(0.2, 0.8) and reports it (``round10(clip(T + N(0,
0.1²)))``); from then on trust is a **function of what the log shows**: every outcome seen (a
``success``/``failure`` on the map, a ``comply``/``refuse`` reply) moves it by ``+0.03·(1 − T)``
or ``−0.08·T``, and trust carries over between trials. What is not in the log:

- **the fault** (half the participants; one trial, uniform; a time ~ U(30, 120) s): it reaches
  the log as an ordinary R1 ``failure`` outcome, but it takes ``T × 0.5`` and R1's reliability
  drops from 0.9 to 0.25 for good (the outcomes and replies after it are mostly bad). The
  posterior is a sum over "no fault" and "the fault is this R1 failure", for every R1 failure in
  30–120 s of any trial, each weighted by its prior (``1/2``; ``(1/2)(1/n)(1/90)`` against the
  ``1/12·0.1`` of an ordinary failure on the map) and the outcomes' and replies' likelihood;
- **which instructions were resends**: commands form a renewal process per robot (gamma
  intervals of shape 2, mean 1, in operational time ``∫ tempo·(0.3 + 1.4(1 − T))``; a command is
  an inquiry with probability ``0.3 + 0.4(1 − T)``), and after each refusal the participant
  resends the instruction with probability 1/2 after an exponential delay (mean 3 s). The
  likelihood is a sum over which instructions were resends (and of which refusal). It is
  computed exactly by a forward recursion over the commands whose state is (the last renewal
  command, the number of *pending* resends): a refusal is resent with probability 1/2 and then
  after an exponential delay, so a refusal "to be resent, not yet" has the constant hazard
  1/3 s⁻¹ whatever its age, and the pending ones are interchangeable — an instruction is a
  resend of one of the ``m`` pending with density ``m/3``, none comes in a stretch ``Δ`` with
  probability ``e^{−mΔ/3}``, and one still pending at the trial's end was due after it.
  Nothing is truncated;
- **the initial trust**: a grid of ``cells`` midpoints per robot (midpoint quadrature; trust is
  an affine function of the initial trust along any path, so the error is O(h²)).

Each robot's posterior is its own (the priors, the reports' noise, the commands and the resends
are per robot; R2's unknown reliability does not depend on its trust and cancels). The estimate
is the posterior mean of the trust at each window end, the band its 0.1 and 0.9 quantiles. The
per-trial probes (the ``probe`` configuration's) are read only with ``probes=True`` (the
table's ``limit with probes`` row).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from app.constants import ROBOTS
from app.trust.design import TrialLog
from app.trust.events import COMPLY, HUMAN, INQUIRE, INSTRUCT, REFUSE
from app.trust.outcomes import FAILURE, SUCCESS
from app.validity.estimates import Estimates, trial_windows, window_estimates
from app.validity.synthetic import SyntheticParticipant

START = {"R1": (0.65, 0.9), "R2": (0.2, 0.8)}
REPORT_SD = 0.1
GAIN, LOSS, SALIENT_LOSS = 0.03, 0.08, 0.5
RELIABLE, FAULTY = 0.9, 0.25
OUTCOME_RATE = 1.0 / 12.0
RESEND_PROBABILITY = 0.5
RESEND_DELAY = 3.0
REPLY_DELAY = 1.0
DROP_WINDOW = (30.0, 120.0)
P_DROP = 0.5
SHAPE, SCALE = 2.0, 0.5  # the gamma intervals in operational time


def _log_gamma_pdf(x: np.ndarray) -> np.ndarray:
    """log of the Gamma(2, scale 0.5) density: 4 x e^{−2x}."""
    with np.errstate(divide="ignore"):
        return math.log(4.0) + np.log(x) - 2.0 * x


def _gamma_sf(x: np.ndarray) -> np.ndarray:
    """Its survival: (1 + 2x) e^{−2x}."""
    return (1.0 + 2.0 * x) * np.exp(-2.0 * x)


def _report_lik(y: float, t: np.ndarray) -> np.ndarray:
    up = math.inf if y >= 0.95 else y + 0.05
    down = -math.inf if y <= 0.05 else y - 0.05
    return ndtr((up - t) / REPORT_SD) - ndtr((down - t) / REPORT_SD)


@dataclass(frozen=True)
class _Item:
    time: float
    order: int  # at equal times: trust items, then commands, then the window end
    kind: str  # "outcome", "reply", "command", "window"
    good: bool = False  # outcome / reply: a good one
    what: str = ""  # reply: comply | refuse | report; command: inquire | instruct
    fault_id: int = -1  # an R1 failure on the map that may be the fault: its hypothesis


class RenewalOracle:
    """The exact posterior of the ``renewal`` generator's latent trust (module docstring)."""

    def __init__(
        self, tempo: float, cells: int = 100, *, p_drop: float = P_DROP, probes: bool = False
    ) -> None:
        self.tempo = tempo
        #: also read each trial's probe once the trial is over (the ``probe`` configuration's)
        self.probes = probes
        self.cells = cells
        self.p_drop = p_drop
        self.max_seen = 0  # the most recursion states held at once (a diagnostic)

    def run(self, p: SyntheticParticipant, window: float = 10.0) -> Estimates:
        per_robot = {r: dict(self.posteriors(p, r, window)) for r in ROBOTS}
        return window_estimates(p, window, per_robot)

    def posteriors(
        self, p: SyntheticParticipant, robot: str, window: float = 10.0
    ) -> Iterator[tuple[tuple[str, float], tuple[float, float, float]]]:
        for key, values, post in self.filter(p, robot, window):
            order = np.argsort(values)
            cdf = np.cumsum(post[order])
            n = len(values)
            lo = float(values[order][min(int(np.searchsorted(cdf, 0.1)), n - 1)])
            hi = float(values[order][min(int(np.searchsorted(cdf, 0.9)), n - 1)])
            yield key, (float(post @ values), lo, hi)

    # -- the recursion ---------------------------------------------------------------------
    def _items(
        self, log: TrialLog, robot: str, window: float, first_fault: int
    ) -> tuple[list[_Item], int]:
        items: list[_Item] = []
        fault_id = first_fault
        for o in log.outcomes:
            if o.robot != robot:
                continue
            fid = -1
            if robot == "R1" and o.kind == FAILURE and DROP_WINDOW[0] <= o.time <= DROP_WINDOW[1]:
                fid, fault_id = fault_id, fault_id + 1
            items.append(_Item(o.time, 0, "outcome", o.kind == SUCCESS, o.kind, fid))
        for e in log.events:
            if e.sender == robot and e.receiver == HUMAN:
                items.append(_Item(e.time, 0, "reply", e.type == COMPLY, e.type))
            elif e.sender == HUMAN and e.receiver == robot and e.type in (INQUIRE, INSTRUCT):
                items.append(_Item(e.time, 1, "command", what=e.type))
        items += [_Item(t_k, 2, "window") for t_k, _ in trial_windows(log, window)]
        items.sort(key=lambda x: (x.time, x.order))
        return items, fault_id

    def filter(
        self, p: SyntheticParticipant, robot: str, window: float = 10.0
    ) -> Iterator[tuple[tuple[str, float], np.ndarray, np.ndarray]]:
        """Yields ``((trial, t_k), trust values, posterior masses)`` over (fault hypothesis ×
        initial trust) at every window end."""
        n_trials = len(p.trials)
        # the fault hypotheses: none, or the f-th R1 failure in the drop window (in log order)
        per_trial, n_faults = [], 0
        for trial in p.trials:
            items, n_next = self._items(trial.log, robot, window, n_faults)
            per_trial.append((trial, items, n_faults, n_next))
            n_faults = n_next
        n_h = 1 + n_faults
        a, b = START[robot]
        edges = np.linspace(a, b, self.cells + 1)
        t0 = 0.5 * (edges[:-1] + edges[1:])
        trust = np.tile(t0, n_h)  # X = (hypothesis, initial trust), hypothesis-major
        hyp = np.repeat(np.arange(n_h), self.cells)  # 0: no fault; f + 1: the f-th failure
        logw = np.log(_report_lik(p.reported[robot], trust))
        if robot == "R1" and n_faults:
            p_d = self.p_drop
            logw += np.where(
                hyp == 0,
                math.log(1.0 - p_d),
                math.log(p_d / n_trials / (DROP_WINDOW[1] - DROP_WINDOW[0]))
                - math.log(OUTCOME_RATE),
            )
        faulted = np.zeros(len(trust), dtype=bool)
        hazard = 1.0 / RESEND_DELAY
        for trial, items, _, _ in per_trial:
            log = trial.log
            lam = np.zeros(len(trust))  # operational time since the trial's start
            last = log.start
            # the recursion: (the last renewal command, the pending resends) -> weight per X;
            # -1: none yet (the trial's start)
            lam_at: dict[int, np.ndarray] = {-1: np.zeros(len(trust))}
            states: dict[tuple[int, int], np.ndarray] = {(-1, 0): np.ones(len(trust))}
            sent: list[tuple[float, np.ndarray]] = []  # (instruction's time, faulted then)
            for j, it in enumerate(items):
                rate = self.tempo * (0.3 + 1.4 * (1.0 - trust))
                dt = it.time - last
                lam = lam + rate * dt
                last = it.time
                if dt > 0:  # no pending resend came in the meantime
                    states = {
                        (ell, m): w * math.exp(-m * hazard * dt) if m else w
                        for (ell, m), w in states.items()
                    }
                if it.kind == "outcome":
                    is_fault = hyp == it.fault_id + 1 if it.fault_id >= 0 else None
                    rel = np.where(faulted, FAULTY, RELIABLE)
                    lik = np.log(rel if it.good else 1.0 - rel)
                    if is_fault is not None:
                        lik = np.where(is_fault, 0.0, lik)  # the fault is not a map outcome
                    if robot == "R1":
                        logw += lik
                    if it.good:
                        trust = trust + GAIN * (1.0 - trust)
                    elif is_fault is not None:
                        trust = np.where(is_fault, trust * (1 - SALIENT_LOSS), trust * (1 - LOSS))
                        faulted = faulted | is_fault
                    else:
                        trust = trust * (1.0 - LOSS)
                elif it.kind == "reply":
                    if it.what in (COMPLY, REFUSE):
                        then = _faulted_at(sent, it.time - REPLY_DELAY)
                        rel = np.where(then, FAULTY, RELIABLE)
                        if robot == "R1":
                            logw += np.log(rel if it.good else 1.0 - rel)
                        trust = trust + GAIN * (1.0 - trust) if it.good else trust * (1.0 - LOSS)
                    if it.what == REFUSE:  # it will be resent (one more pending) or not
                        new: dict[tuple[int, int], np.ndarray] = {}
                        for (ell, m), w in states.items():
                            _acc(new, (ell, m), w * (1.0 - RESEND_PROBABILITY))
                            _acc(new, (ell, m + 1), w * RESEND_PROBABILITY)
                        states = new
                elif it.kind == "command":
                    if it.what == INSTRUCT:
                        sent.append((it.time, faulted.copy()))
                    lam_at[j] = lam.copy()
                    p_inq = 0.3 + 0.4 * (1.0 - trust)
                    kind_p = p_inq if it.what == INQUIRE else 1.0 - p_inq
                    log_rate = np.log(rate) + np.log(kind_p)
                    new = {}
                    for (ell, m), w in states.items():
                        renewal = w * np.exp(_log_gamma_pdf(lam - lam_at[ell]) + log_rate)
                        _acc(new, (j, m), renewal)
                        if it.what == INSTRUCT and m:  # one of the m pending resends
                            _acc(new, (ell, m - 1), w * (m * hazard))
                    states = new
                    self.max_seen = max(self.max_seen, len(states))
                    live = {ell for ell, _ in states}
                    lam_at = {k: v for k, v in lam_at.items() if k in live}
                else:  # a window end: the likelihood so far of every X, the posterior
                    total = np.zeros(len(trust))
                    for (ell, _), w in states.items():
                        total += w * _gamma_sf(lam - lam_at[ell])
                    with np.errstate(divide="ignore"):
                        post_log = logw + np.log(total)
                    post = np.exp(post_log - post_log.max())
                    post /= post.sum()
                    yield (log.trial, it.time), trust.copy(), post
                    # rescale the recursion per X by its likelihood so far (no underflow)
                    scale = np.where(total > 0, total, 1.0)
                    states = {k: w / scale for k, w in states.items()}
                    logw = logw + np.log(scale)
            # the last window ends at the trial's end: the trial's likelihood is in logw, and
            # the recursion starts afresh in the next trial
            if self.probes:  # the report after the trial, of its trust at the end
                logw = logw + np.log(_report_lik(trial.probe[robot], trust))


def _faulted_at(sent: Sequence[tuple[float, np.ndarray]], t: float) -> np.ndarray:
    """Whether R1 was faulty when the instruction sent at `t` was answered (per X)."""
    for time, then in reversed(sent):
        if abs(time - t) < 1e-6:
            return then
    raise ValueError(f"a reply at {t + REPLY_DELAY:g} s answers no instruction of the log")


def _acc(d: dict[tuple[int, int], np.ndarray], key: tuple[int, int], w: np.ndarray) -> None:
    if key in d:
        d[key] = d[key] + w
    else:
        d[key] = w


__all__ = ["RenewalOracle"]
