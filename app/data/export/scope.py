"""What an export covers: the participants and trials of a scope, loaded once (`load_scope`),
with what the protocol adds (`StudyInfo`), and the helpers every row builder shares."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from sqlalchemy.orm import Session

from app.data.export.reasons import AttentionRule
from app.data.repositories import exports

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
    #: what a builder could not write, in words (the codebook lists them; shared by `only`)
    notes: list[str] = field(default_factory=list)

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
            self.notes,
        )


def studies_in(s: Session) -> list[tuple[str, int]]:
    """(study, participants) for every study in the database."""
    return [(c.study, c.participants) for c in exports.studies_in(s)]


def load_scope(
    s: Session, *, study: str | None = None, studies: Mapping[str, StudyInfo] | None = None
) -> Scope:
    """Participants (of `study`, or all) sorted by code, their trials, and the row counts."""
    return scope_of(
        exports.scope_participants(s, study),
        exports.study_trials(s),
        exports.replacements(s),
        exports.log_counts(s),
        studies=studies,
        study=study,
    )


def scope_of(
    participants_read: Iterable[exports.ScopeParticipant],
    study_trials: Iterable[exports.StudyTrialRecord],
    replaced_by: Mapping[int, int],
    counts: dict[str, Counter[int]],
    *,
    studies: Mapping[str, StudyInfo] | None = None,
    study: str | None = None,
) -> Scope:
    """The scope of these participants: sorted by code, each with their study trials in the
    order created and a replaced trial followed by its replacements."""
    participants = [
        ParticipantRef(p.id, p.code, p.study, dict((p.assignment or {}).get("labels") or {}))
        for p in participants_read
    ]
    participants.sort(key=lambda p: p.code)
    by_id = {p.id: p for p in participants}
    per_participant: dict[int, list[TrialRef]] = {p.id: [] for p in participants}
    for st in study_trials:
        owner = by_id.get(st.participant_id)
        if owner is None:
            continue
        trial_id, replaces, seen = st.trial_id, None, set()
        while True:
            per_participant[owner.id].append(
                TrialRef(
                    trial_id,
                    owner,
                    st.id,
                    st.phase,
                    st.condition,
                    st.strategy,
                    st.block,
                    st.slot,
                    st.seed,
                    replaces,
                )
            )
            seen.add(trial_id)
            nxt = replaced_by.get(trial_id)
            if nxt is None or nxt in seen:
                break
            trial_id, replaces = nxt, trial_id
    trials = [t for p in participants for t in per_participant[p.id]]
    return Scope(participants, trials, dict(studies or {}), counts, study)


# -- helpers -----------------------------------------------------------------------------------
def utc(t: datetime | None) -> datetime | None:
    """A stored time as aware UTC (SQLite hands back naive UTC)."""
    if t is None:
        return None
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def in_columns(header: Sequence[str], values: Mapping[str, Any]) -> Row:
    """The row of a file of columns ``header`` from its values by column name (KeyError, or
    ValueError for a name that is not a column: a builder and its columns disagree)."""
    if len(values) != len(header):
        raise ValueError(f"columns {sorted(set(values) - set(header))} are not in the file")
    return tuple(values[c] for c in header)


def as_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def joined(values: Sequence[Any] | None, empty: str | None = None) -> str | None:
    """Values joined by |; an empty list as `empty` (so it differs from a missing value)."""
    if values is None:
        return None
    if not values:
        return empty
    return "|".join(str(v) for v in values)


__all__ = [
    "TRUST_ITEMS",
    "ParticipantRef",
    "Row",
    "Scope",
    "StudyInfo",
    "TrialRef",
    "as_json",
    "in_columns",
    "joined",
    "load_scope",
    "scope_of",
    "studies_in",
    "utc",
]
