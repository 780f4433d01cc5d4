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
"""

from __future__ import annotations

import math

import numpy as np

from app.autonomy.seen import IdleWatch
from app.constants import SEED_MAX
from app.game.engine import Game
from app.game.scenario import generate_scenario
from app.game.settings import DEFAULT_SETTINGS
from app.participants import ParticipantSettings
from app.participants import SyntheticParticipant as Person
from app.participants.participant import INTERMISSION
from app.participants.settings import PARTICIPANT_THETA, CommandSettings
from app.trust.design import TrialLog
from app.trust.outcomes import FAILURE, SUCCESS, Outcome
from app.validity.synthetic import SyntheticParticipant, SyntheticTrial, TruePath

PRACTICE_AUTONOMY = {"R1": 0.9, "R2": 0.1}
MAIN_AUTONOMY = {"R1": 0.5, "R2": 0.5}
DROP_STEPS = 3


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
) -> tuple[TrialLog, TruePath, float | None]:
    player = person.start_trial(condition)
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
    return log, TruePath(times or (0.0,), values or (person.trust.snapshot(),)), dropped_at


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
    practice, _, _ = _play(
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
        log, truth, dropped_at = _play(
            person,
            f"{pid}-{k + 1}",
            int(rng.integers(SEED_MAX + 1)),
            MAIN_AUTONOMY,
            drop_at,
            started_at=clock + INTERMISSION,
        )
        assert log.ended_at is not None
        clock = log.ended_at
        trials.append(SyntheticTrial(log, truth, _ratings(person), dropped_at))
    return SyntheticParticipant(pid, reported, tuple(trials), drop_trial, practice.ended_at)


def participants_practice(
    n: int, rng: np.random.Generator, *, tempo: float
) -> tuple[list[TrialLog], dict[str, dict[str, float]]]:
    """A pilot: `n` practice trials (autonomy 0.9 / 0.1) and the trust reported after each."""
    logs, reported = [], {}
    for i in range(n):
        person = Person(int(rng.integers(SEED_MAX + 1)), _settings(tempo))
        log, _, _ = _play(
            person, f"pilot{i}", int(rng.integers(SEED_MAX + 1)), PRACTICE_AUTONOMY, condition=None
        )
        logs.append(log)
        reported[log.trial] = _ratings(person)
    return logs, reported


__all__ = ["participants_participant", "participants_practice"]
