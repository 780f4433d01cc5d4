"""The practice phase's evidence for grounding: the logs of the completed practice trials (with
the outcomes their view showed, for the trust-dynamics model) and the trust reported after each
of them (the practice probe).

With the trust-dynamics model's idle drain (a population ``drain`` above 0, or ``drain`` among
the parameters fitted to the practice) the grounding also reads the seconds each practice game's
view showed a robot idle: :func:`practice_games` reads what replays each game (its columns and
applied inputs, in the read thread) and :func:`with_idle_time` replays them (in the compute
process) through the watch the live study controller feeds (app.autonomy.seen.replay_exposures),
so the drain is fitted on the input the live filter reads.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from sqlalchemy.orm import Session

from app.autonomy.seen import SEEN_EVENT_KINDS, replay_exposures, seen_outcomes
from app.data.models import TrialStatus
from app.data.repositories import study as study_repo
from app.data.repositories import trials as trials_repo
from app.game.stored import applied_inputs, build_game
from app.study.flow import ROBOTS, PageKind, scaled
from app.study.protocol import TrustModelSettings, TrustProbe
from app.trust.design import TrialLog
from app.trust.events import RelationalEvent
from app.trust.outcomes import Outcome
from app.trust.registry import DYNAMICS


def practice_logs(s: Session, participant_id: int) -> list[TrialLog]:
    """The relational-event logs of the participant's completed practice trials."""
    logs = []
    for st in study_repo.study_trials(s, participant_id, phase="practice"):
        trial = trials_repo.latest_trial_by_id(s, st.trial_id)
        if trial is None or trial.status != str(TrialStatus.ENDED):
            continue  # only completed practice trials are fitted
        outcome = trials_repo.outcome_of(s, trial.id)
        end = outcome.time if outcome is not None else trial.time
        events = tuple(
            RelationalEvent(e.time, e.sender, e.receiver, e.type, e.weight)
            for e in trials_repo.relational_events(s, trial.id)
        )
        outcomes = tuple(trial_outcomes(s, trial.id))
        logs.append(TrialLog(f"practice{st.index}", 0.0, float(end), events, outcomes))
    return logs


@dataclass(frozen=True)
class StoredGame:
    """What replays one practice game (plain values: it goes to the compute process)."""

    trial: str  # the practice log's trial name
    fields: dict[str, Any]  # seed, settings, autonomy, repair
    inputs: tuple[tuple[int, str | None, Any], ...]  # (tick, reason, payload), as logged
    tick: int  # the outcome's tick


def reads_idle_time(settings: TrustModelSettings) -> bool:
    """Whether the grounding reads the practice games' idle time: the trust-dynamics model
    with a population drain above 0 or ``drain`` fitted to the practice."""
    if settings.trust_model != DYNAMICS:
        return False
    return float(settings.dynamics_population().drain) > 0 or "drain" in settings.dynamics_free


def practice_games(s: Session, participant_id: int) -> list[StoredGame]:
    """What replays each completed practice game of :func:`practice_logs`, in the same order."""
    games = []
    for st in study_repo.study_trials(s, participant_id, phase="practice"):
        trial = trials_repo.latest_trial_by_id(s, st.trial_id)
        if trial is None or trial.status != str(TrialStatus.ENDED):
            continue
        outcome = trials_repo.outcome_of(s, trial.id)
        until = max(trial.tick, outcome.tick if outcome is not None else 0)
        games.append(
            StoredGame(
                f"practice{st.index}",
                {
                    "seed": trial.seed,
                    "settings": dict(trial.settings or {}),
                    "autonomy": dict(trial.autonomy or {}),
                    "repair": dict(trial.repair or {}),
                },
                tuple(
                    (i.tick, i.reason, i.payload)
                    for i in trials_repo.logged_inputs(s, trial.id, until_tick=until)
                ),
                until,
            )
        )
    return games


def with_idle_time(
    logs: Sequence[TrialLog], games: Sequence[StoredGame], window: float | None = None
) -> list[TrialLog]:
    """`logs` with the idle exposures of their games, each replayed (a log without its game,
    or whose game's replay does not reach its end, keeps none); with `window` (the fit's
    filter window, the protocol's ``trust.window``) each stretch is also cut where a window
    ends, as the live study controller cuts a main game's at its filter's window ends
    (app.autonomy.seen.replay_exposures): the fit reads the practice as the live filter reads
    a game."""
    by_trial: Mapping[str, StoredGame] = {g.trial: g for g in games}
    out = []
    for log in logs:
        g = by_trial.get(log.trial)
        if g is None:
            out.append(log)
            continue
        game = build_game(g.fields)
        exposures = replay_exposures(
            game, applied_inputs(g.inputs), until_tick=g.tick, window=window
        )
        if game.outcome is None or abs(game.outcome.time - log.end) > 1e-9:
            out.append(log)  # the log and its replay disagree: no idle time rather than wrong
            continue
        out.append(replace(log, exposures=tuple(x for x in exposures if x.time <= log.end)))
    return out


def trial_outcomes(s: Session, trial_id: int) -> list[Outcome]:
    """What the trial's view showed the robots do (app.autonomy.seen), from its game events."""
    rows = trials_repo.game_events_of_kinds(s, trial_id, SEEN_EVENT_KINDS)
    return seen_outcomes(((e.time, e.kind, e.actor, e.data) for e in rows), ROBOTS)


def practice_probes(
    s: Session, participant_id: int, probe: TrustProbe
) -> dict[str, dict[str, float]]:
    """The trust reported after each practice trial (practice probe), scaled to [0, 1]."""
    out: dict[str, dict[str, float]] = {}
    items = [r.lower() for r in ROBOTS]
    for answer in study_repo.answers_of(
        s, participant_id, kind=PageKind.PRACTICE.value, items=items
    ):
        if answer.numeric is None:
            continue
        g = scaled(answer.numeric, probe.min, probe.max)
        out.setdefault(f"practice{answer.trial}", {})[answer.item.upper()] = g
    return {t: g for t, g in out.items() if len(g) == len(ROBOTS)}


__all__ = [
    "StoredGame",
    "practice_games",
    "practice_logs",
    "practice_probes",
    "reads_idle_time",
    "trial_outcomes",
    "with_idle_time",
]
