"""What an export covers: the participants and trials of a scope, loaded once (`load_scope`),
with what the protocol adds (`StudyInfo`), and the helpers every row builder shares."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.data.export.reasons import AttentionRule
from app.data.models import (
    AutonomyChange,
    GameEventRow,
    RelationalEventRow,
    Trial,
    TrialInput,
    TrustWindow,
)
from app.data.study_models import StudyParticipant, StudyTrial
from app.data.synthetic_models import LatentTrustRow

Row = tuple[Any, ...]
TRUST_ITEMS = {"r1": "R1", "r2": "R2"}


@dataclass(frozen=True, slots=True)
class StudyInfo:
    """What the database does not hold about a study: from its protocol (labels, scales)."""

    labels: Mapping[str, str] = field(default_factory=dict)  # condition id -> neutral label
    scales: Mapping[tuple[str, str], tuple[float, float]] = field(default_factory=dict)
    # (instrument, item) -> (min, max); instrument "*" matches any
    conditions: tuple[str, ...] = ()
    fluency: tuple[str, ...] = ()
    tlx: tuple[str, ...] = ()
    probe_scale: tuple[float, float] = (0.0, 10.0)
    attention: AttentionRule | None = None  # None: the protocol is not known
    dropout_minutes: float | None = None

    @classmethod
    def from_protocol(cls, protocol: Any) -> StudyInfo:
        scales: dict[tuple[str, str], tuple[float, float]] = {}
        t = protocol.surveys.trust
        for item in ("r1", "r2"):
            scales[("trust_survey", item)] = (t.min, t.max)
        probe = protocol.trust_probe
        for kind in ("trust_probe", "practice"):
            for item in ("r1", "r2"):
                scales[(kind, item)] = (probe.min, probe.max)
        for item in protocol.surveys.fluency:
            scales[("fluency", item.id)] = (item.min, item.max)
        for item in protocol.nasa_tlx.items:
            scales[("nasa_tlx", item.id)] = (item.min, item.max)
        return cls(
            labels={c.id: c.label for c in protocol.main.conditions},
            scales=scales,
            conditions=tuple(c.id for c in protocol.main.conditions),
            fluency=tuple(i.id for i in protocol.surveys.fluency),
            tlx=tuple(i.id for i in protocol.nasa_tlx.items) if protocol.nasa_tlx.enabled else (),
            probe_scale=(probe.min, probe.max),
            attention=AttentionRule(
                enabled=bool(protocol.attention_checks.enabled),
                max_failures=int(protocol.attention_checks.max_failures),
                on_exclusion=str(protocol.attention_checks.on_exclusion),
            ),
            dropout_minutes=protocol.main.dropout_after_minutes,
        )


@dataclass(frozen=True, slots=True)
class ParticipantRef:
    id: int
    code: str
    study: str
    #: the team name each condition had for them (assignment's labels; empty: the protocol's)
    labels: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class TrialRef:
    id: int
    participant: ParticipantRef
    study_trial_id: int
    phase: str
    condition: str | None
    strategy: str | None
    block: int | None
    index: int
    seed: int
    replaces: int | None  # the trial this one replaced (restart policy 'replace')


@dataclass
class Scope:
    """The participants and trials an export covers, and per-trial row counts."""

    participants: list[ParticipantRef]
    trials: list[TrialRef]
    studies: dict[str, StudyInfo]
    counts: dict[str, Counter[int]]  # table -> trial id -> rows
    selected: str | None = None  # the study exported (None: every study)

    def info(self, study: str) -> StudyInfo:
        return self.studies.get(study) or StudyInfo()

    def total(self, table: str) -> int:
        c = self.counts[table]
        return sum(c[t.id] for t in self.trials)

    def only(self, code: str) -> Scope:
        """The same scope narrowed to one participant."""
        return Scope(
            [p for p in self.participants if p.code == code],
            [t for t in self.trials if t.participant.code == code],
            self.studies,
            self.counts,
            self.selected,
        )


def studies_in(s: Session) -> list[tuple[str, int]]:
    """(study, participants) for every study in the database."""
    rows = s.execute(
        select(StudyParticipant.study, func.count())
        .group_by(StudyParticipant.study)
        .order_by(StudyParticipant.study)
    )
    return [(str(a), int(b)) for a, b in rows]


def _counts(s: Session, model: Any) -> Counter[int]:
    return Counter(
        {
            int(t): int(n)
            for t, n in s.execute(select(model.trial_id, func.count()).group_by(model.trial_id))
        }
    )


def load_scope(
    s: Session, *, study: str | None = None, studies: Mapping[str, StudyInfo] | None = None
) -> Scope:
    """Participants (of `study`, or all) sorted by code, their trials, and the row counts."""
    q = select(
        StudyParticipant.id,
        StudyParticipant.code,
        StudyParticipant.study,
        StudyParticipant.assignment,
    )
    if study is not None:
        q = q.where(StudyParticipant.study == study)
    participants = [
        ParticipantRef(int(i), str(c), str(st), dict((a or {}).get("labels") or {}))
        for i, c, st, a in s.execute(q)
    ]
    participants.sort(key=lambda p: p.code)
    by_id = {p.id: p for p in participants}
    replaced_by = {
        int(a): int(b)
        for a, b in s.execute(
            select(Trial.id, Trial.replaced_by_id).where(Trial.replaced_by_id.is_not(None))
        )
        if b is not None
    }
    per_participant: dict[int, list[TrialRef]] = {p.id: [] for p in participants}
    for st in s.execute(
        select(
            StudyTrial.id,
            StudyTrial.participant_id,
            StudyTrial.trial_id,
            StudyTrial.phase,
            StudyTrial.condition,
            StudyTrial.strategy,
            StudyTrial.block,
            StudyTrial.index.label("slot"),  # not "index": a row's own method
            StudyTrial.seed,
        ).order_by(StudyTrial.id)
    ):
        owner = by_id.get(int(st.participant_id))
        if owner is None:
            continue
        trial_id, replaces, seen = int(st.trial_id), None, set()
        while True:
            per_participant[owner.id].append(
                TrialRef(
                    trial_id,
                    owner,
                    int(st.id),
                    str(st.phase),
                    st.condition,
                    st.strategy,
                    st.block,
                    int(st.slot),
                    int(st.seed),
                    replaces,
                )
            )
            seen.add(trial_id)
            nxt = replaced_by.get(trial_id)
            if nxt is None or nxt in seen:
                break
            trial_id, replaces = nxt, trial_id
    trials = [t for p in participants for t in per_participant[p.id]]
    counts = {
        "events": _counts(s, RelationalEventRow),
        "inputs": _counts(s, TrialInput),
        "game_events": _counts(s, GameEventRow),
        "windows": _counts(s, TrustWindow),
        "latent_trust": _counts(s, LatentTrustRow),
        "autonomy": _counts(s, AutonomyChange),
    }
    return Scope(participants, trials, dict(studies or {}), counts, study)


# -- helpers -----------------------------------------------------------------------------------
def utc(t: datetime | None) -> datetime | None:
    """A stored time as aware UTC (SQLite hands back naive UTC)."""
    if t is None:
        return None
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def as_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def joined(values: Sequence[Any] | None, empty: str | None = None) -> str | None:
    """Values joined by |; an empty list as `empty` (so it differs from a missing value)."""
    if values is None:
        return None
    if not values:
        return empty
    return "|".join(str(v) for v in values)


#: a scope this small is selected in SQL (``IN``); a larger one by reading the table and filtering
NARROW = 500


def narrow(query: Any, column: Any, ids: set[int]) -> Any:
    """`query` restricted to `ids` in SQL when they are few (the JSON bundle's one participant),
    else unchanged: the callers filter rows themselves."""
    return query.where(column.in_(sorted(ids))) if len(ids) <= NARROW else query


def grouped_by_participant(
    s: Session, scope: Scope, model: Any, *columns: Any, order: Sequence[Any]
):
    """Rows of a per-participant table for the scope's participants, grouped by participant."""
    wanted = {p.id for p in scope.participants}
    grouped: dict[int, list[Any]] = {}
    q = narrow(select(model.participant_id, *columns), model.participant_id, wanted)
    for row in s.execute(q.order_by(*order)):
        if row[0] in wanted:
            grouped.setdefault(int(row[0]), []).append(row)
    return grouped


__all__ = [
    "NARROW",
    "TRUST_ITEMS",
    "ParticipantRef",
    "Row",
    "Scope",
    "StudyInfo",
    "TrialRef",
    "as_json",
    "grouped_by_participant",
    "joined",
    "load_scope",
    "narrow",
    "studies_in",
    "utc",
]
