"""Synthetic participants with a known latent trust, for validating the trust filter.

Four generators, each producing a participant's practice reports and a sequence of main trials
(trust carries over between trials, as in a study), with the latent trust of each robot known
at every instant:

- ``brem``: the relational event model itself (``app.trust.simulate``), trust a step function:
  the best case for the filter, whose model is the generator.
- ``participants``: the platform's synthetic participant (app.participants) playing the real
  game; its latent trust is moved by what it sees, its commands follow its own BREM hazard with
  that trust (see app.validity.participants).
- ``renewal``: trust is driven by what the participant experiences, not by the BREM. Every
  robot outcome the participant sees moves trust (a good one by ``GAIN·(1 − T)``, a bad one by
  ``−LOSS·T``: losses weigh more); a robot fault at a time inside a trial brings a salient
  failure (``T ← T·(1 − SALIENT_LOSS)``) and from then on mostly bad outcomes. Outcomes are the
  robot's replies to instructions (comply good, refuse bad) and what it is seen to do on the map
  (a Poisson stream per robot). Commands form a renewal process per robot, not a Poisson one
  (gamma intervals, shape 2, in time rescaled by the rate), with a rate *linear* in distrust and
  a command mix that shifts to inquiries as trust falls (low trust: more checking); after a
  refusal the participant often resends the instruction (seek confirmation). Neither its trust
  nor its commands come from the BREM; see docs/validity.md.
- ``threshold``: the BREM's statistics, but trust acts on the rate through a hinge instead of
  ``exp(theta_trust·G)``: the rate is flat for ``G ≥ 0.5`` and up to six times higher at ``G = 0``
  (people start checking only once their trust has fallen).

Every generator takes a ``tempo`` that multiplies the command rates, so that a bench can set the
commands per trial (``calibrate_tempo``).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Mapping

import numpy as np

from app.constants import ROBOTS
from app.trust.design import TrialLog
from app.trust.events import COMPLY, HUMAN, INQUIRE, INSTRUCT, REFUSE, REPORT, RelationalEvent
from app.trust.outcomes import FAILURE, SUCCESS, Outcome
from app.trust.simulate import simulate_trial
from app.validity.hawkes import hawkes_participant, hawkes_practice
from app.validity.participants import participants_participant, participants_practice
from app.validity.synthetic import SyntheticParticipant, SyntheticTrial, TruePath

#: A level below this while the latent trust is at least HIGH_TRUST (no drop placed in the
#: trial) is a false alarm.
DROP_THRESHOLD = 0.5
HIGH_TRUST = 0.6
#: sd of a participant's report around the latent trust, before rounding to the 0-10 scale.
REPORT_SD = 0.1

# the BREM generator's theta (trust in the theta_pop range of the default protocol)
BREM_THETA = np.array([-2.0, -2.3, 0.03, -0.05, 0.02, -1.75])

# the renewal generator
GAIN = 0.03
LOSS = 0.08
SALIENT_LOSS = 0.5
RELIABLE = 0.9
FAULTY = 0.25
OUTCOME_RATE = 1.0 / 12.0  # outcomes seen on the map per robot per second
RESEND_PROBABILITY = 0.5
RESEND_DELAY = 3.0  # mean, s


def report(g: float, rng: np.random.Generator, sd: float = REPORT_SD) -> float:
    """A 0-10 answer about latent trust `g`, divided by 10."""
    return round(float(np.clip(g + rng.normal(0.0, sd), 0.0, 1.0)) * 10) / 10


def _walk(g: float, rng: np.random.Generator, sd: float = 0.05) -> float:
    return float(np.clip(g + rng.normal(0.0, sd), 0.05, 0.95))


# -- the BREM and the threshold generator: a step path simulated exactly ----------------------
def hinge(g: float) -> float:
    """The threshold generator's rate multiplier: 1 for g >= 0.5, rising linearly to 6 at 0."""
    return 1.0 + 5.0 * max(0.0, DROP_THRESHOLD - g) / DROP_THRESHOLD


def _step_trial(
    kind: str,
    trial: str,
    before: Mapping[str, float],
    after: Mapping[str, float] | None,
    drop_at: float | None,
    rng: np.random.Generator,
    tempo: float,
    duration: float,
) -> TrialLog:
    theta = BREM_THETA.copy()
    theta[:2] += math.log(tempo)
    if kind == "threshold":  # exp(eta + log hinge(g)): the hinge enters through theta_trust = 1
        theta[-1] = 1.0

        def shape(g: Mapping[str, float]) -> dict[str, float]:
            return {r: math.log(hinge(v)) for r, v in g.items()}
    else:

        def shape(g: Mapping[str, float]) -> dict[str, float]:
            return dict(g)

    a = shape(before)
    b = shape(after) if after is not None else a
    breaks = (drop_at,) if drop_at is not None else ()

    def path(t: float) -> Mapping[str, float]:
        return b if drop_at is not None and t >= drop_at else a

    return simulate_trial(
        theta, path, rng, trial=trial, end=duration, robots=ROBOTS, trust_breaks=breaks
    )


def step_participant(
    kind: str,
    pid: str,
    rng: np.random.Generator,
    *,
    tempo: float = 1.0,
    n_trials: int = 4,
    drop: bool = False,
    duration: float = 150.0,
) -> SyntheticParticipant:
    """A participant of the ``brem`` or ``threshold`` generator.

    R1 starts high (0.65-0.9), R2 anywhere (0.1-0.9); between trials each moves a little
    (sd 0.05). With `drop`, R1 falls to 0.1-0.35 at a time in 30-120 s of one trial.
    """
    g = {"R1": float(rng.uniform(0.65, 0.9)), "R2": float(rng.uniform(0.1, 0.9))}
    reported = {r: report(v, rng) for r, v in g.items()}
    drop_trial = int(rng.integers(n_trials)) if drop else None
    trials = []
    for k in range(n_trials):
        tid = f"{pid}-{k + 1}"
        if k > 0:
            g = {r: _walk(v, rng) for r, v in g.items()}
        t_drop = None
        if k == drop_trial:
            t_drop = float(rng.uniform(30.0, 120.0))
            low = {**g, "R1": float(rng.uniform(0.1, 0.35))}
            log = _step_trial(kind, tid, g, low, t_drop, rng, tempo, duration)
            truth = TruePath((0.0, t_drop), (dict(g), dict(low)))
            g = low
        else:
            log = _step_trial(kind, tid, g, None, None, rng, tempo, duration)
            truth = TruePath((0.0,), (dict(g),))
        probe = {r: report(v, rng) for r, v in g.items()}
        trials.append(SyntheticTrial(log, truth, probe, t_drop))
    return SyntheticParticipant(pid, reported, tuple(trials), drop_trial)


# -- the renewal generator: experience-driven trust, non-Poisson commands ------------------------------------------------------------
class _ExperienceTrial:
    """One trial of the renewal generator (see the module docstring)."""

    def __init__(
        self,
        trial: str,
        trust: dict[str, float],
        reliability: dict[str, float],
        fault_at: float | None,
        rng: np.random.Generator,
        tempo: float,
        duration: float,
    ) -> None:
        self.trial, self.trust, self.reliability = trial, trust, reliability
        self.fault_at, self.rng, self.tempo, self.duration = fault_at, rng, tempo, duration
        self.events: list[RelationalEvent] = []
        self.outcomes: list[Outcome] = []  # what is seen on the map (replies are events)
        self.times: list[float] = [0.0]
        self.values: list[dict[str, float]] = [dict(trust)]

    def rate(self, robot: str) -> float:
        return self.tempo * (0.3 + 1.4 * (1.0 - self.trust[robot]))

    def outcome(self, t: float, robot: str, good: bool, loss: float = LOSS) -> None:
        g = self.trust[robot]
        self.trust[robot] = g + GAIN * (1.0 - g) if good else g * (1.0 - loss)
        self.times.append(t)
        self.values.append(dict(self.trust))

    def run(self) -> tuple[TrialLog, TruePath]:
        rng = self.rng
        # scheduled: (time, order, kind, robot, payload); kinds: cmd, reply, outcome, fault, resend
        queue: list[tuple[float, int, str, str, str]] = []
        order = 0

        def schedule(t: float, kind: str, robot: str, payload: str = "") -> None:
            nonlocal order
            order += 1
            bisect.insort(queue, (t, order, kind, robot, payload))

        # renewal clocks per robot: operational time left until the next command
        left = {r: float(rng.gamma(2.0, 0.5)) for r in ROBOTS}
        for r in ROBOTS:
            schedule(float(rng.exponential(1.0 / OUTCOME_RATE)), "outcome", r)
        if self.fault_at is not None:
            schedule(self.fault_at, "fault", "R1")
        t = 0.0
        while True:
            # the next command under the current (constant until the next scheduled item) rates
            horizon = min(queue[0][0] if queue else math.inf, self.duration)
            due = {r: t + left[r] / self.rate(r) for r in ROBOTS}
            robot = min(due, key=due.__getitem__)
            if due[robot] < horizon:
                for r in ROBOTS:
                    left[r] -= (due[robot] - t) * self.rate(r)
                t = due[robot]
                left[robot] = float(rng.gamma(2.0, 0.5))
                self._command(t, robot, schedule)
                continue
            for r in ROBOTS:
                left[r] -= (horizon - t) * self.rate(r)
            t = horizon
            if t >= self.duration:
                break
            _, _, kind, robot, payload = queue.pop(0)
            if kind == "reply":
                self.events.append(RelationalEvent(t, robot, HUMAN, payload))
                if payload == COMPLY:
                    self.outcome(t, robot, True)
                elif payload == REFUSE:
                    self.outcome(t, robot, False)
                    if rng.random() < RESEND_PROBABILITY:
                        schedule(t + float(rng.exponential(RESEND_DELAY)), "resend", robot)
            elif kind == "resend":
                self._send(t, robot, INSTRUCT, schedule)
            elif kind == "outcome":
                good = bool(rng.random() < self.reliability[robot])
                self.outcomes.append(Outcome(t, robot, SUCCESS if good else FAILURE))
                self.outcome(t, robot, good)
                schedule(t + float(rng.exponential(1.0 / OUTCOME_RATE)), "outcome", robot)
            elif kind == "fault":
                self.reliability[robot] = FAULTY
                self.outcomes.append(Outcome(t, robot, FAILURE))
                self.outcome(t, robot, False, loss=SALIENT_LOSS)
        log = TrialLog(self.trial, 0.0, self.duration, tuple(self.events), tuple(self.outcomes))
        return log, TruePath(tuple(self.times), tuple(self.values))

    def _command(self, t: float, robot: str, schedule: Callable[..., None]) -> None:
        p_inquire = 0.3 + 0.4 * (1.0 - self.trust[robot])
        self._send(t, robot, INQUIRE if self.rng.random() < p_inquire else INSTRUCT, schedule)

    def _send(self, t: float, robot: str, kind: str, schedule: Callable[..., None]) -> None:
        self.events.append(RelationalEvent(t, HUMAN, robot, kind))
        if t + 1.0 <= self.duration:
            if kind == INQUIRE:
                reply = REPORT
            else:
                reply = COMPLY if self.rng.random() < self.reliability[robot] else REFUSE
            schedule(t + 1.0, "reply", robot, reply)


def experience_participant(
    pid: str,
    rng: np.random.Generator,
    *,
    tempo: float = 1.0,
    n_trials: int = 4,
    drop: bool = False,
    duration: float = 150.0,
) -> SyntheticParticipant:
    """A participant of the renewal generator; with `drop`, R1 develops a fault."""
    trust = {"R1": float(rng.uniform(0.65, 0.9)), "R2": float(rng.uniform(0.2, 0.8))}
    reliability = {"R1": RELIABLE, "R2": float(rng.uniform(0.3, 0.9))}
    reported = {r: report(v, rng) for r, v in trust.items()}
    drop_trial = int(rng.integers(n_trials)) if drop else None
    trials = []
    for k in range(n_trials):
        fault = float(rng.uniform(30.0, 120.0)) if k == drop_trial else None
        sim = _ExperienceTrial(f"{pid}-{k + 1}", trust, reliability, fault, rng, tempo, duration)
        log, truth = sim.run()
        trust = dict(sim.trust)
        probe = {r: report(v, rng) for r, v in trust.items()}
        trials.append(
            SyntheticTrial(
                log, truth, probe, fault if fault is not None and fault < duration else None
            )
        )
    return SyntheticParticipant(pid, reported, tuple(trials), drop_trial)


GENERATORS = ("brem", "participants", "renewal", "threshold", "hawkes")


def participant(
    generator: str,
    pid: str,
    rng: np.random.Generator,
    *,
    tempo: float = 1.0,
    n_trials: int = 4,
    drop: bool = False,
    duration: float = 150.0,
) -> SyntheticParticipant:
    """A participant of the named generator (see GENERATORS)."""
    if generator == "participants":
        return participants_participant(
            pid, rng, tempo=tempo, n_trials=n_trials, drop=drop, duration=duration
        )
    if generator == "renewal":
        return experience_participant(
            pid, rng, tempo=tempo, n_trials=n_trials, drop=drop, duration=duration
        )
    if generator == "hawkes":
        return hawkes_participant(
            pid, rng, tempo=tempo, n_trials=n_trials, drop=drop, duration=duration
        )
    if generator in ("brem", "threshold"):
        return step_participant(
            generator, pid, rng, tempo=tempo, n_trials=n_trials, drop=drop, duration=duration
        )
    raise ValueError(f"unknown generator {generator!r}; one of {', '.join(GENERATORS)}")


def generator_theta(generator: str, tempo: float) -> dict[str, float] | None:
    """The BREM theta that generated the commands, where one did (``brem``, ``participants``)."""
    from app.trust.statistics import STATISTIC_NAMES

    if generator == "brem":
        theta = BREM_THETA.copy()
    elif generator == "participants":
        from app.participants.settings import PARTICIPANT_THETA

        theta = np.array([PARTICIPANT_THETA[n] for n in STATISTIC_NAMES])
    else:
        return None
    theta[:2] += math.log(tempo)
    return dict(zip(STATISTIC_NAMES, map(float, theta), strict=True))


def commands(log: TrialLog) -> int:
    return sum(1 for e in log.events if e.sender == HUMAN and e.type in (INQUIRE, INSTRUCT))


def calibrate_tempo(
    generator: str,
    target: float,
    rng: np.random.Generator,
    *,
    n: int = 12,
    rounds: int = 3,
    duration: float = 150.0,
) -> float:
    """A tempo giving about `target` commands per trial (median), by a few rounds of rescaling."""
    tempo = target / 25.0
    for _ in range(rounds):
        counts: list[int] = []
        for i in range(n):  # the bench's mix: half the participants with a drop
            p = participant(
                generator, f"cal{i}", rng, tempo=tempo, drop=bool(i % 2), duration=duration
            )
            counts.extend(commands(t.log) for t in p.trials)
        measured = max(float(np.median(counts)), 0.5)
        tempo *= target / measured
    return tempo


def practice_trials(
    generator: str,
    n: int,
    rng: np.random.Generator,
    *,
    tempo: float,
    duration: float = 150.0,
) -> tuple[list[TrialLog], dict[str, dict[str, float]]]:
    """A pilot's practice: `n` trials without a drop and the trust reported after each."""
    if generator == "participants":
        return participants_practice(n, rng, tempo=tempo)
    if generator == "hawkes":
        return hawkes_practice(n, rng, tempo=tempo, duration=duration)
    logs, reported = [], {}
    for i in range(n):
        p = participant(generator, f"pilot{i}", rng, tempo=tempo, n_trials=1, duration=duration)
        trial = p.trials[0]
        logs.append(trial.log)
        reported[trial.log.trial] = dict(trial.probe)
    return logs, reported


__all__ = [
    "DROP_THRESHOLD",
    "GENERATORS",
    "HIGH_TRUST",
    "calibrate_tempo",
    "commands",
    "generator_theta",
    "participant",
    "practice_trials",
    "report",
]
