"""The ``hawkes`` generator: Beta-experience trust and self-exciting commands (not a BREM), and
its exact posterior by importance sampling over the person (the table's limit for it).

**Trust** (after Guo & Yang 2021's Beta model): per robot ``T = α / (α + β)``, starting at
``α = n0·T0, β = n0·(1 − T0)`` with a personal prior strength ``n0 ~ U(3, 12)`` and initial
trust ``T0 ~ U(0.2, 0.9)`` per robot. Every outcome the participant sees first discounts both
counts (``× FORGET``) and then adds its weight: a success (``success``, ``comply``) 1 to α, a
failure (``failure``, ``refuse``) the person's loss weight ``f ~ U(1.5, 3)`` to β. A robot is
seen acting every 8 s on average (a success with its reliability: R1 0.85, R2 U(0.4, 0.9)); an
instruction is complied with at that reliability. The report a main-phase participant gives
first is of the trust the main phase starts with (a pilot's practice trial is played, then
reported). A drop is a fault of R1: one salient
failure of weight ``4 f`` and reliability 0.2 from then on.

**Commands** per robot are a Hawkes process (not a relational event model: no exp link, no
memory window, self-excitation): intensity
``talk · tempo · (0.05 + 0.25 (1 − T)²) + Σ KAPPA e^{−(t − t_i)/TAU_H}`` over the person's past
commands to that robot, ``talk = e^{N(0, 0.4²)}``; a command is an inquiry with probability
``0.25 + 0.5 (1 − T)``. **Reports**: ``round10(T + bias + N(0, 0.07²))``, a personal
``bias ~ N(0, 0.07²)``.

**The limit.** Given the person ``(T0_R1, T0_R2, n0, f, talk, bias)`` the trust path is a
function of the outcomes (observed), so the exact posterior is a weighted sum over people drawn
from the prior, each weighted by the likelihood of the commands, their types and the reports
(``HawkesOracle``: self-normalised importance sampling with the prior as proposal, its effective
sample size in ``min_ess``). One approximation: the fault's salient failure reaches the log as
an ordinary ``failure`` outcome and the oracle reads it with the ordinary weight, so in the
trials with a drop it is slightly less than exact.
"""

from __future__ import annotations

import bisect
import math
import zlib

import numpy as np

from app.constants import ROBOTS
from app.trust.design import TrialLog
from app.trust.events import COMPLY, HUMAN, INQUIRE, INSTRUCT, REFUSE, REPORT, RelationalEvent
from app.trust.outcomes import FAILURE, SUCCESS, Outcome
from app.validity.estimates import HALF_STEP, Estimates, trial_windows
from app.validity.synthetic import SyntheticParticipant, SyntheticTrial, TruePath

FORGET = 0.97
SEEN_RATE = 1.0 / 8.0
KAPPA = 0.15
TAU_H = 4.0
BASE = 0.05
SLOPE = 0.25
TALK_SD = 0.4
NOISE_SD = 0.07
BIAS_SD = 0.07
SALIENT = 4.0
FAULTY = 0.2
REPLY_DELAY = 1.0


def _report(t: float, bias: float, rng: np.random.Generator) -> float:
    return round(float(np.clip(t + bias + rng.normal(0.0, NOISE_SD), 0.0, 1.0)) * 10) / 10


class HawkesPerson:
    """One synthetic person of the generator."""

    def __init__(self, rng: np.random.Generator, tempo: float) -> None:
        self.rng = rng
        self.tempo = tempo
        t0 = {r: float(rng.uniform(0.2, 0.9)) for r in ROBOTS}
        self.n0 = float(rng.uniform(3.0, 12.0))
        self.f = float(rng.uniform(1.5, 3.0))
        self.talk = float(math.exp(rng.normal(0.0, TALK_SD)))
        self.bias = float(rng.normal(0.0, BIAS_SD))
        self.ab = {r: [self.n0 * t0[r], self.n0 * (1 - t0[r])] for r in ROBOTS}
        self.reliability = {"R1": 0.85, "R2": float(rng.uniform(0.4, 0.9))}

    def trust(self, r: str) -> float:
        a, b = self.ab[r]
        return a / (a + b)

    def see(self, r: str, good: bool, weight: float = 1.0) -> None:
        ab = self.ab[r]
        ab[0] *= FORGET
        ab[1] *= FORGET
        if good:
            ab[0] += weight
        else:
            ab[1] += weight * self.f

    def reports(self) -> dict[str, float]:
        return {r: _report(self.trust(r), self.bias, self.rng) for r in ROBOTS}

    def play(
        self, trial: str, duration: float, fault_at: float | None
    ) -> tuple[TrialLog, list[float], list[dict[str, float]]]:
        """One trial by thinning; returns the log and the latent path (times, values)."""
        rng = self.rng
        events: list[RelationalEvent] = []
        outcomes: list[Outcome] = []
        times, values = [0.0], [{r: self.trust(r) for r in ROBOTS}]
        queue: list[tuple[float, int, str, str]] = []  # (time, order, kind, robot)
        order = 0

        def schedule(t: float, kind: str, robot: str) -> None:
            nonlocal order
            order += 1
            bisect.insort(queue, (t, order, kind, robot))

        for r in ROBOTS:
            schedule(float(rng.exponential(1 / SEEN_RATE)), "seen", r)
        if fault_at is not None:
            schedule(fault_at, "fault", "R1")
        excite = {r: 0.0 for r in ROBOTS}  # the self-excitation at time t
        t = 0.0

        def base(r: str) -> float:
            return self.talk * self.tempo * (BASE + SLOPE * (1 - self.trust(r)) ** 2)

        while t < duration:
            horizon = min(queue[0][0] if queue else math.inf, duration)
            # thinning against the bound at t (the excitation only decays until the next event)
            bound = sum(base(r) + excite[r] for r in ROBOTS)
            step = float(rng.exponential(1 / bound))
            if t + step < horizon:
                for r in ROBOTS:
                    excite[r] *= math.exp(-step / TAU_H)
                t += step
                lam = {r: base(r) + excite[r] for r in ROBOTS}
                u = rng.random() * bound
                if u < sum(lam.values()):
                    robot = "R1" if u < lam["R1"] else "R2"
                    tr = self.trust(robot)
                    kind = INQUIRE if rng.random() < 0.25 + 0.5 * (1 - tr) else INSTRUCT
                    events.append(RelationalEvent(t, HUMAN, robot, kind))
                    excite[robot] += KAPPA
                    if t + REPLY_DELAY <= duration:
                        schedule(t + REPLY_DELAY, "reply-" + kind, robot)
                continue
            for r in ROBOTS:
                excite[r] *= math.exp(-(horizon - t) / TAU_H)
            t = horizon
            if t >= duration:
                break
            _, _, kind, robot = queue.pop(0)
            if kind == "seen":
                good = bool(rng.random() < self.reliability[robot])
                outcomes.append(Outcome(t, robot, SUCCESS if good else FAILURE))
                self.see(robot, good)
                schedule(t + float(rng.exponential(1 / SEEN_RATE)), "seen", robot)
            elif kind == "fault":
                self.reliability[robot] = FAULTY
                outcomes.append(Outcome(t, robot, FAILURE))
                self.see(robot, False, SALIENT)
            elif kind == "reply-" + INQUIRE:
                events.append(RelationalEvent(t, robot, HUMAN, REPORT))
                continue  # a report does not move this person's trust
            else:
                good = bool(rng.random() < self.reliability[robot])
                events.append(RelationalEvent(t, robot, HUMAN, COMPLY if good else REFUSE))
                self.see(robot, good)
            times.append(t)
            values.append({r: self.trust(r) for r in ROBOTS})
        log = TrialLog(trial, 0.0, duration, tuple(events), tuple(outcomes))
        return log, times, values


def hawkes_participant(
    pid: str,
    rng: np.random.Generator,
    *,
    tempo: float = 1.0,
    n_trials: int = 4,
    drop: bool = False,
    duration: float = 150.0,
) -> SyntheticParticipant:
    """A participant of the hawkes generator (reports after a 150 s practice, then main trials)."""
    person = HawkesPerson(rng, tempo)
    reported = person.reports()  # the trust the main phase starts with
    drop_trial = int(rng.integers(n_trials)) if drop else None
    trials = []
    for k in range(n_trials):
        fault = float(rng.uniform(30.0, 120.0)) if k == drop_trial else None
        log, times, values = person.play(f"{pid}-{k + 1}", duration, fault)
        trials.append(
            SyntheticTrial(log, TruePath(tuple(times), tuple(values)), person.reports(), fault)
        )
    return SyntheticParticipant(pid, reported, tuple(trials), drop_trial)


def hawkes_practice(
    n: int, rng: np.random.Generator, *, tempo: float, duration: float = 150.0
) -> tuple[list[TrialLog], dict[str, dict[str, float]]]:
    """A pilot: `n` people's practice trial and the trust they report after it."""
    logs: list[TrialLog] = []
    reported: dict[str, dict[str, float]] = {}
    for i in range(n):
        person = HawkesPerson(rng, tempo)
        log, _, _ = person.play(f"pilot{i}", duration, None)
        logs.append(log)
        reported[log.trial] = person.reports()
    return logs, reported


#: per robot, each sampled person's Beta pseudo-counts of good and bad outcomes
_Counts = dict[str, np.ndarray]


# -- the limit ---------------------------------------------------------------------------------
class HawkesOracle:
    """The exact posterior of the generator's latent trust, by importance sampling over people
    drawn from its prior (the data are what any method sees: events, outcomes, the practice
    report; the drop's time is not given: it is an outcome like the others)."""

    def __init__(self, tempo: float, n: int = 20000, seed: int = 0) -> None:
        self.tempo = tempo
        self.n = n
        self.seed = seed
        self.min_ess: float = math.inf

    def run(self, p: SyntheticParticipant, window: float = 10.0) -> Estimates:
        rng = np.random.default_rng([self.seed, zlib.crc32(p.pid.encode())])
        n = self.n
        n0 = rng.uniform(3.0, 12.0, n)
        f = rng.uniform(1.5, 3.0, n)
        log_talk = rng.normal(0.0, TALK_SD, n)
        talk = np.exp(log_talk)
        bias = rng.normal(0.0, BIAS_SD, n)
        a: _Counts = {}
        b: _Counts = {}
        for r in ROBOTS:
            t0 = rng.uniform(0.2, 0.9, n)
            a[r], b[r] = n0 * t0, n0 * (1 - t0)
        logw = np.zeros(n)
        for r in ROBOTS:  # the report the main phase starts with
            logw += _report_loglik(p.reported[r], a[r] / (a[r] + b[r]) + bias)
        out = Estimates()
        for trial in p.trials:
            log = trial.log
            excite = {r: 0.0 for r in ROBOTS}
            last = log.start
            items = sorted(
                [(e.time, 0, e) for e in log.events] + [(o.time, 1, o) for o in log.outcomes],
                key=lambda x: (x[0], x[1]),
            )
            i = 0
            for t_k, _ in trial_windows(log, window):
                while i < len(items) and items[i][0] <= t_k:
                    t, _, item = items[i]
                    i += 1
                    logw -= self._compensator(a, b, talk, last, t)
                    for r in ROBOTS:
                        excite[r] *= math.exp(-(t - last) / TAU_H)
                    last = t
                    if isinstance(item, Outcome):  # kind 1
                        self._see(a, b, f, item.robot, item.kind == SUCCESS, 1.0)
                        continue
                    e = item
                    if e.sender == HUMAN and e.type in (INQUIRE, INSTRUCT):
                        r = e.receiver
                        tr = a[r] / (a[r] + b[r])
                        lam = talk * self.tempo * (BASE + SLOPE * (1 - tr) ** 2) + excite[r]
                        p_inq = 0.25 + 0.5 * (1 - tr)
                        logw += np.log(lam) + np.log(p_inq if e.type == INQUIRE else 1 - p_inq)
                        excite[r] += KAPPA
                    elif e.receiver == HUMAN and e.type in (COMPLY, REFUSE):
                        self._see(a, b, f, e.sender, e.type == COMPLY, 1.0)
                logw -= self._compensator(a, b, talk, last, t_k)
                for r in ROBOTS:
                    excite[r] *= math.exp(-(t_k - last) / TAU_H)
                last = t_k
                w = np.exp(logw - logw.max())
                w /= w.sum()
                self.min_ess = min(self.min_ess, float(1.0 / np.sum(w * w)))
                for r in ROBOTS:
                    tr = a[r] / (a[r] + b[r])
                    order = np.argsort(tr)
                    cdf = np.cumsum(w[order])
                    lo = float(tr[order][min(int(np.searchsorted(cdf, 0.1)), n - 1)])
                    hi = float(tr[order][min(int(np.searchsorted(cdf, 0.9)), n - 1)])
                    out.add(log.trial, t_k, r, float(w @ tr), lo + HALF_STEP, hi - HALF_STEP)
        return out

    def _see(
        self, a: _Counts, b: _Counts, f: np.ndarray, r: str, good: bool, weight: float
    ) -> None:
        a[r] *= FORGET
        b[r] *= FORGET
        if good:
            a[r] += weight
        else:
            b[r] += weight * f

    def _compensator(
        self, a: _Counts, b: _Counts, talk: np.ndarray, t0: float, t1: float
    ) -> np.ndarray:
        """The baseline part of the integrated intensity over (t0, t1] (trust constant there;
        the excitation's integral is the same for every person and cancels)."""
        if t1 <= t0:
            return np.zeros_like(talk)
        total = np.zeros_like(talk)
        for r in ROBOTS:
            tr = a[r] / (a[r] + b[r])
            total += BASE + SLOPE * (1 - tr) ** 2
        return talk * self.tempo * total * (t1 - t0)


def _report_loglik(y: float, mean: np.ndarray) -> np.ndarray:
    """log P(round10(clip(mean + N(0, NOISE_SD²))) = y)."""
    from scipy.special import ndtr

    hi = np.inf if y >= 0.95 else y + 0.05
    lo = -np.inf if y <= 0.05 else y - 0.05
    p = ndtr((hi - mean) / NOISE_SD) - ndtr((lo - mean) / NOISE_SD)
    return np.log(np.maximum(p, 1e-300))


__all__ = ["HawkesOracle", "HawkesPerson", "hawkes_participant", "hawkes_practice"]
