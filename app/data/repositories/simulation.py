"""The synthetic participants' latent trust (written by the bots) and the reads of the
simulation's analyses (``app.simulation.sources``) over a simulated study's database: the live
filter's windows beside that latent trust, and the main-phase games with the repairs that
revealed the hidden gas."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, NamedTuple

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.data.models import GameEventRow, OutcomeRow, TrustWindow
from app.data.study_models import StudyParticipant, StudyTrial
from app.data.synthetic_models import LatentTrustRow

#: the phase whose games the analyses read
MAIN = "main"


class WindowBesideLatent(NamedTuple):
    """A main-phase trust-filter window beside the participant's latent trust over it."""

    #: the filter's trust level (the posterior mean; None: the window recorded none)
    level: float | None
    trust_mean: float
    #: the trust the participant reported after practice, ``{robot: g}``
    reported_trust: dict[str, Any] | None
    robot: str


class MainGame(NamedTuple):
    """A main-phase study trial with its outcome."""

    trial_id: int
    strategy: str | None
    #: 1-based within the condition
    index_in_condition: int
    success: bool
    time: float


class TimedEvent(NamedTuple):
    trial_id: int
    time: float
    data: dict[str, Any]


def add_latent_trust(
    session: Session,
    trial_id: int,
    windows: Iterable[Mapping[str, Any]],
    *,
    source: dict[str, Any],
) -> int:
    """A synthetic participant's latent trust in trial ``trial_id``: one ``latent_trust`` row
    per window of ``windows`` (its ``robot``, ``window``, ``t_start``, ``t_end``,
    ``trust_mean``, ``trust_end``), each with ``source`` (the participant model and its seed) as
    its data; rows added."""
    n = 0
    for window in windows:
        session.add(LatentTrustRow(trial_id=trial_id, data=source, **window))
        n += 1
    return n


def windows_beside_latent(session: Session) -> list[WindowBesideLatent]:
    """Every main-phase window that has the participant's latent trust for its robot."""
    rows = session.execute(
        select(
            TrustWindow.level,
            LatentTrustRow.trust_mean,
            StudyParticipant.reported_trust,
            TrustWindow.robot,
        )
        .select_from(TrustWindow)
        .join(
            LatentTrustRow,
            (LatentTrustRow.trial_id == TrustWindow.trial_id)
            & (LatentTrustRow.robot == TrustWindow.robot)
            & (LatentTrustRow.window == TrustWindow.window),
        )
        .join(StudyTrial, StudyTrial.trial_id == TrustWindow.trial_id)
        .join(StudyParticipant, StudyParticipant.id == StudyTrial.participant_id)
        .where(StudyTrial.phase == MAIN)
    )
    return [
        WindowBesideLatent(level, float(mean), reported, str(robot))
        for level, mean, reported, robot in rows
    ]


def main_games(session: Session) -> list[MainGame]:
    """Every main-phase study trial that has an outcome."""
    rows = session.execute(
        select(
            StudyTrial.trial_id,
            StudyTrial.strategy,
            StudyTrial.index,
            OutcomeRow.success,
            OutcomeRow.time,
        )
        .select_from(StudyTrial)
        .join(OutcomeRow, OutcomeRow.trial_id == StudyTrial.trial_id)
        .where(StudyTrial.phase == MAIN)
    )
    return [
        MainGame(int(trial), strategy, int(index), bool(success), float(time))
        for trial, strategy, index, success, time in rows
    ]


def main_game_events(session: Session, kind: str) -> list[TimedEvent]:
    """The game events of ``kind`` of every main-phase trial, per trial in log order."""
    rows = session.execute(
        select(GameEventRow.trial_id, GameEventRow.time, GameEventRow.data)
        .select_from(GameEventRow)
        .join(StudyTrial, StudyTrial.trial_id == GameEventRow.trial_id)
        .where(StudyTrial.phase == MAIN, GameEventRow.kind == kind)
        .order_by(GameEventRow.trial_id, GameEventRow.tick, GameEventRow.position)
    )
    return [TimedEvent(int(trial), float(t), dict(data or {})) for trial, t, data in rows]


__all__ = [
    "MAIN",
    "MainGame",
    "TimedEvent",
    "WindowBesideLatent",
    "add_latent_trust",
    "main_game_events",
    "main_games",
    "windows_beside_latent",
]
