"""The ``participants`` generator: the platform's synthetic participant (app.participants)
playing the real game, its latent trust the ground truth.

Each participant plays one practice trial (robots at autonomy 0.9 and 0.1, as in the study) and
answers the trust survey (the filter's G0) at its end, then `n_trials` main trials with both robots at
autonomy 0.5, answering the trust probe after each. Its latent trust is moved by what it sees
(app.participants.trust) and drives its commands through its own hazard. For a drop, at a time
in 30-120 s of one trial the participant sees R1 fail badly: three ``failure`` steps of its own
trust model in a row (each takes the participant's sensitivity × 0.25 of the trust in R1); its
model then lets trust relax back toward its set point (time constant 60 s), so these drops are
transient, as that model says they are. Each trial's log carries, besides the messages and the
outcomes, the stretches the view showed a robot idle (app.autonomy.seen.IdleWatch, computed
from the views as the platform computes it; the participant's own judgement is not read), and its real times
(``started_at``/``ended_at`` on one clock per participant, the practice from 0): each trial
starts the participant's intermission (app.participants.participant.INTERMISSION, 30 s) after
the previous one ended, as the participant's trust relaxes over it. The `tempo` multiplies the command hazard (its
baselines move by ``log(tempo)``; at most one command per 2 s, as the model has it).

Each main trial also carries the participant's own record of it (``SyntheticTrial.stream``, a
`Stream`), for this generator's limit (app.validity.limits_participants) and for nothing else:
every trust event it applied (the step before its sensitivity), every relaxation (the tick's
length and which robots looked pointless), and every tick's command draw (the BREM's linear
predictors without the trust term and the offset, whether a cap held the draw back, which dyad
was sent). Each is a function of the views and the log, not of the participant's traits; the
record draws nothing, so the data are the same with or without it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from app.autonomy.seen import IdleWatch
from app.constants import SEED_MAX
from app.game.engine import Game
from app.game.human_commands import CommandSampler
from app.game.inputs import Input, Inquire, Instruct
from app.game.scenario import generate_scenario
from app.game.settings import DEFAULT_SETTINGS
from app.participants import ParticipantSettings
from app.participants import SyntheticParticipant as Person
from app.participants.participant import INTERMISSION
from app.participants.settings import PARTICIPANT_THETA, CommandSettings, TrustSettings
from app.participants.trust import LatentTrust
from app.trust.design import TrialLog
from app.trust.outcomes import FAILURE, SUCCESS, Outcome
from app.trust.statistics import TRUST_COLUMN
from app.validity.synthetic import SyntheticParticipant, SyntheticTrial, TruePath

#: stream ops: a trust event ``(EVENT, robot index, signed step)``; a relaxation ``(RELAX, dt,
#: pointless per robot)``; a tick's command draw ``(DRAW, t, dt, capped, linear predictors per
#: dyad or None when capped, the dyad sent or -1)``; dyads robot-major, inquire then instruct
EVENT, RELAX, DRAW = "event", "relax", "draw"
PRACTICE_AUTONOMY = {"R1": 0.9, "R2": 0.1}
MAIN_AUTONOMY = {"R1": 0.5, "R2": 0.5}
DROP_STEPS = 3


@dataclass(frozen=True)
class Stream:
    """What moved a participant's trust in one trial and each tick's command draw, in order."""

    ops: tuple[tuple, ...]


class RecordingTrust(LatentTrust):
    """The participant's latent trust, recording each event and relaxation into `ops`."""

    def __init__(
        self,
        settings: TrustSettings,
        initial: Mapping[str, float],
        set_point: float,
        sensitivity: float = 1.0,
    ) -> None:
        super().__init__(settings, initial, set_point, sensitivity)
        self.ops: list[tuple] = []

    def event(self, robot: str, kind: str) -> float:
        self.ops.append((EVENT, self.robots.index(robot), self.step_size(kind)))
        return super().event(robot, kind)

    def relax(self, dt: float, pointless: Iterable[str] = ()) -> None:
        looks = tuple(pointless)
        if dt > 0:
            self.ops.append((RELAX, dt, tuple(r in looks for r in self.robots)))
        super().relax(dt, looks)


class RecordingSampler(CommandSampler):
    """The participant's command sampler, recording each tick's draw into `ops`."""

    def __init__(self, like: CommandSampler, rng: np.random.Generator, ops: list[tuple]) -> None:
        super().__init__(
            like.theta,
            like.robots,
            rng,
            memory=like.tracker.memory,
            min_gap=like.min_gap,
            max_commands=like.max_commands,
        )
        self.ops = ops

    def sample(
        self,
        t: float,
        dt: float,
        trust: Mapping[str, float],
        where: Callable[[str], int],
        scale: float = 1.0,
    ) -> Input | None:
        capped = self.capped(t, dt)
        endogenous = [float(v) for i, v in enumerate(self.theta) if i != TRUST_COLUMN]
        eta = None if capped else tuple(self.tracker.linear_predictors(endogenous))
        command = super().sample(t, dt, trust, where, scale)
        dyad = -1
        if isinstance(command, Inquire | Instruct):
            kind = "inquire" if isinstance(command, Inquire) else "instruct"
            dyad = [(r, k) for _, r, k in self.tracker.dyads].index((command.robot, kind))
        self.ops.append((DRAW, t, dt, capped, eta, dyad))
        return command


def _settings(tempo: float) -> ParticipantSettings:
    theta = dict(PARTICIPANT_THETA)
    theta["baseline_inquire"] += math.log(tempo)
    theta["baseline_instruct"] += math.log(tempo)
    return ParticipantSettings(commands=CommandSettings(theta=theta, max_per_trial=1000))


def _play(
    person: Person,
    trial: str,
    seed: int,
    autonomy: dict[str, float],
    drop_at: float | None = None,
    condition: str | None = "main",
    started_at: float | None = None,
) -> tuple[TrialLog, TruePath, float | None, Stream | None]:
    trust = person.trust
    ops = trust.ops if isinstance(trust, RecordingTrust) else None
    first = 0 if ops is None else len(ops)
    player = person.start_trial(condition)
    if ops is not None:  # the same sampler, recording (it has drawn nothing yet)
        player.sampler = RecordingSampler(player.sampler, player.rng, ops)
    game = Game(generate_scenario(seed, DEFAULT_SETTINGS), DEFAULT_SETTINGS, autonomy, seed)
    dropped_at = None
    watch = IdleWatch(person.robots)  # what the platform computes from the same views
    seen: list[Outcome] = []  # what the view showed the robots do: the drop's failure here
    while True:
        view = game.human_view()
        if drop_at is not None and dropped_at is None and float(view["time"]) >= drop_at:
            for _ in range(DROP_STEPS):
                person.trust.event("R1", "failure")
            dropped_at = float(view["time"])
            seen.append(Outcome(dropped_at, "R1", FAILURE))
        if view.get("outcome") is None:
            watch.see(view)
        inputs = player.decide(view)
        if game.outcome is not None:
            break
        game.step(inputs)
    person.end_trial(player)
    end = float(game.outcome.time)
    # the successes the participant saw and the failure of a lost trial (player.events)
    seen += [
        Outcome(min(t, end), robot, kind)
        for t, robot, kind in player.events
        if kind in (SUCCESS, FAILURE)
    ]
    seen.sort(key=lambda o: o.time)
    log = TrialLog(
        trial,
        0.0,
        end,
        tuple(e for e in game.relational_log if e.time <= end),
        tuple(seen),
        tuple(x for x in watch.exposures if x.time <= end),
        started_at,
        None if started_at is None else started_at + end,
    )
    times = tuple(t for t, _ in player.trust_log)
    values = tuple(dict(v) for _, v in player.trust_log)
    stream = None if ops is None else Stream(tuple(ops[first:]))
    truth = TruePath(times or (0.0,), values or (person.trust.snapshot(),))
    return log, truth, dropped_at, stream


def _ratings(person: Person) -> dict[str, float]:
    return {r: v / 10 for r, v in person.trust_ratings(0, 10).items()}


def participants_participant(
    pid: str,
    rng: np.random.Generator,
    *,
    tempo: float = 1.0,
    n_trials: int = 4,
    drop: bool = False,
    duration: float = 150.0,  # the game decides when a trial ends (its outcome)
) -> SyntheticParticipant:
    del duration
    person = Person(int(rng.integers(SEED_MAX + 1)), _settings(tempo))
    traits = person.traits  # its trust, recording what moves it (the same state and steps)
    person.trust = RecordingTrust(
        person.settings.trust, traits.initial, traits.set_point, traits.sensitivity
    )
    practice, _, _, _ = _play(
        person,
        f"{pid}-practice",
        int(rng.integers(SEED_MAX + 1)),
        PRACTICE_AUTONOMY,
        condition=None,
        started_at=0.0,
    )
    reported = _ratings(person)
    # the study's clock: each trial starts the participant's intermission after the last
    # ended (its trust relaxes over it, app.participants.participant), as a study's trial
    # records' timestamps would say
    assert practice.ended_at is not None
    clock = practice.ended_at
    drop_trial = int(rng.integers(n_trials)) if drop else None
    trials = []
    for k in range(n_trials):
        drop_at = float(rng.uniform(30.0, 120.0)) if k == drop_trial else None
        log, truth, dropped_at, stream = _play(
            person,
            f"{pid}-{k + 1}",
            int(rng.integers(SEED_MAX + 1)),
            MAIN_AUTONOMY,
            drop_at,
            started_at=clock + INTERMISSION,
        )
        assert log.ended_at is not None
        clock = log.ended_at
        trials.append(SyntheticTrial(log, truth, _ratings(person), dropped_at, stream))
    return SyntheticParticipant(pid, reported, tuple(trials), drop_trial, practice.ended_at)


def participants_practice(
    n: int, rng: np.random.Generator, *, tempo: float
) -> tuple[list[TrialLog], dict[str, dict[str, float]]]:
    """A pilot: `n` practice trials (autonomy 0.9 / 0.1) and the trust reported after each."""
    logs, reported = [], {}
    for i in range(n):
        person = Person(int(rng.integers(SEED_MAX + 1)), _settings(tempo))
        log, _, _, _ = _play(
            person, f"pilot{i}", int(rng.integers(SEED_MAX + 1)), PRACTICE_AUTONOMY, condition=None
        )
        logs.append(log)
        reported[log.trial] = _ratings(person)
    return logs, reported


__all__ = [
    "DRAW",
    "EVENT",
    "PRACTICE_AUTONOMY",
    "RELAX",
    "RecordingSampler",
    "RecordingTrust",
    "Stream",
    "participants_participant",
    "participants_practice",
]
