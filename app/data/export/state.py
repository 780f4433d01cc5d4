"""Whether an export is of a finished study or a snapshot of one still running.

A study is *running* when, at the export's snapshot, a participant of it is still active
(has neither finished nor left), a game of it is pending, running or paused, or its study
record (the console's ``studies``) is open or paused — more data may come. The export says so
in ``datapackage.json`` (``sartrust.state``), ``codebook.md`` and the command's output, and
``sartrust analyze`` repeats it in the report: the analysis of a running study is partial.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import Any

from sqlalchemy.orm import Session

from app.data.console_models import StudyStatus
from app.data.export.scope import Scope
from app.data.models import LIVE_STATUSES
from app.data.repositories import exports
from app.data.study_models import ParticipantStatus


@dataclass(frozen=True)
class ExportState:
    state: str  # finished | running
    participants: int
    active_participants: int
    live_games: int
    study_status: dict[str, str]  # study name -> open | paused | closed (studies with a record)

    @property
    def running(self) -> bool:
        return self.state == "running"

    def sentence(self) -> str:
        """One line for a person (empty for a finished study)."""
        if not self.running:
            return ""
        parts = []
        open_ = [f"{n} is {st}" for n, st in sorted(self.study_status.items()) if st != "closed"]
        if open_:
            parts.append("; ".join(open_))
        if self.active_participants:
            parts.append(
                f"{self.active_participants} of {self.participants} participants have not finished"
            )
        if self.live_games:
            parts.append(f"{self.live_games} game(s) in progress")
        return (
            "the study is still running (" + ", ".join(parts) + "): this export is a snapshot "
            "and its analysis is partial"
        )

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["note"] = self.sentence()
        return d


def export_state(s: Session, scope: Scope) -> ExportState:
    return state_of(
        scope,
        exports.participant_statuses(s),
        exports.trials_in_status(s, LIVE_STATUSES),
        exports.study_statuses(s),
    )


def state_of(
    scope: Scope,
    participants: Iterable[exports.IdStatus],
    live_trials: Iterable[exports.IdStatus],
    studies: Iterable[exports.NameStatus],
) -> ExportState:
    """The state of the scope's studies from every participant's, live trial's and study
    record's status."""
    ids = {p.id for p in scope.participants}
    statuses = [p.status for p in participants if p.id in ids]
    active = sum(1 for st in statuses if st == ParticipantStatus.ACTIVE)
    trial_ids = {t.id for t in scope.trials}
    live = sum(1 for t in live_trials if t.id in trial_ids and t.status in LIVE_STATUSES)
    names = (
        {scope.selected} if scope.selected is not None else {p.study for p in scope.participants}
    )
    study_status = {r.name: r.status for r in studies if r.name in names}
    running = active > 0 or live > 0 or any(st != StudyStatus.CLOSED for st in study_status.values())
    return ExportState(
        state="running" if running else "finished",
        participants=len(statuses),
        active_participants=active,
        live_games=live,
        study_status=study_status,
    )


__all__ = ["ExportState", "export_state", "state_of"]
