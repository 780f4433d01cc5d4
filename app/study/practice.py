"""The practice phase's evidence for grounding: the logs of the completed practice trials (with
the outcomes their view showed, for the trust-dynamics model) and the trust reported after each
of them (the practice probe)."""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.autonomy.seen import SUCCESS_EVENTS, seen_outcomes
from app.data.models import TrialStatus
from app.data.repositories import study as study_repo
from app.data.repositories import trials as trials_repo
from app.study.flow import ROBOTS, PageKind, scaled
from app.study.protocol import TrustProbe
from app.trust.design import TrialLog
from app.trust.events import RelationalEvent
from app.trust.outcomes import Outcome

#: the game event kinds that can be an outcome the view shows
SEEN_KINDS = (*sorted(SUCCESS_EVENTS), "outcome")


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


def trial_outcomes(s: Session, trial_id: int) -> list[Outcome]:
    """What the trial's view showed the robots do (app.autonomy.seen), from its game events."""
    rows = trials_repo.game_events_of_kinds(s, trial_id, SEEN_KINDS)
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


__all__ = ["practice_logs", "practice_probes", "trial_outcomes"]
