"""Pure row builders: each yields the rows of one exported file, sorted, from a session.

A builder takes a SQLAlchemy ``Session`` and a :class:`Scope` (which participants and trials,
loaded once with :func:`load_scope`) and yields tuples in the column order of
:mod:`app.data.export.columns`. Values are Python values (str, int, float, bool, datetime,
None); formatting is the writers' job, so the same rows feed CSV, the JSON bundle and the
console. Large tables (events, inputs, game events) are read one trial at a time through the
``(trial_id, tick, position)`` indexes: memory stays flat in the number of events.

Row order: participants by code; a participant's trials in the order they were created (a
replacement right after the trial it replaces); a trial's rows in log order (tick, position).
Call the builders inside one read transaction (:func:`app.data.export.snapshot.snapshot`) so
that an export taken while trials run is consistent.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.constants import ROBOTS
from app.data.export.columns import POSTERIOR_GRID, STATISTICS, wide_table
from app.data.models import (
    AutonomyChange,
    GameEventRow,
    OutcomeRow,
    RelationalEventRow,
    Trial,
    TrialInput,
    TrustWindow,
)
from app.data.study_models import StudyParticipant, StudyTransition, StudyTrial, SurveyAnswer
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
        )


@dataclass(frozen=True, slots=True)
class ParticipantRef:
    id: int
    code: str
    study: str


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
    q = select(StudyParticipant.id, StudyParticipant.code, StudyParticipant.study)
    if study is not None:
        q = q.where(StudyParticipant.study == study)
    participants = [ParticipantRef(int(i), str(c), str(st)) for i, c, st in s.execute(q)]
    participants.sort(key=lambda p: p.code)
    by_id = {p.id: p for p in participants}
    replaced_by = {
        int(a): int(b)
        for a, b in s.execute(
            select(Trial.id, Trial.replaced_by_id).where(Trial.replaced_by_id.is_not(None))
        )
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
            StudyTrial.index,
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
                    int(st.index),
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
    return Scope(participants, trials, dict(studies or {}), counts)


# -- helpers -----------------------------------------------------------------------------------
def utc(t: datetime | None) -> datetime | None:
    """A stored time as aware UTC (SQLite hands back naive UTC)."""
    if t is None:
        return None
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def _json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def _joined(values: Sequence[Any] | None, empty: str | None = None) -> str | None:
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


def _by_participant(s: Session, scope: Scope, model: Any, *columns: Any, order: Sequence[Any]):
    """Rows of a per-participant table for the scope's participants, grouped by participant."""
    wanted = {p.id for p in scope.participants}
    grouped: dict[int, list[Any]] = {}
    q = narrow(select(model.participant_id, *columns), model.participant_id, wanted)
    for row in s.execute(q.order_by(*order)):
        if row[0] in wanted:
            grouped.setdefault(int(row[0]), []).append(row)
    return grouped


# -- participants ------------------------------------------------------------------------------
def _status_reason(p: Any) -> str:
    if p.status == "completed":
        return "reached the debrief"
    if p.status == "excluded":
        return f"sent to the debrief by the attention rule ({p.attention_failures} failed)"
    if p.status == "withdrawn":
        return "withdrew"
    if p.status == "active":
        return "has not reached the debrief"
    return str(p.status)


def participant_rows(s: Session, scope: Scope) -> Iterator[Row]:
    wanted = {p.id for p in scope.participants}
    q = narrow(select(StudyParticipant), StudyParticipant.id, wanted)
    rows = [r for r in s.scalars(q) if r.id in wanted]
    rows.sort(key=lambda r: r.code)
    last_page = {
        int(pid): (int(pos), str(page))
        for pid, pos, page in s.execute(
            narrow(
                select(
                    StudyTransition.participant_id,
                    StudyTransition.to_position,
                    StudyTransition.page,
                ),
                StudyTransition.participant_id,
                wanted,
            ).order_by(StudyTransition.id)
        )
    }
    for r in rows:
        params = r.params or {}
        reported = r.reported_trust or {}
        grounding = r.grounding or {}
        withdrawn = r.status == "withdrawn" or bool(getattr(r, "withdrawn", False))
        page = last_page.get(r.id, (r.position, None))
        yield (
            r.code,
            r.study,
            r.status,
            _status_reason(r),
            bool(r.excluded),
            withdrawn,
            r.order_row,
            _joined(r.condition_order),
            params.get("PROLIFIC_PID"),
            params.get("STUDY_ID"),
            params.get("SESSION_ID"),
            utc(r.created_at),
            utc(r.completed_at),
            utc(r.updated_at),
            r.position,
            page[1] if page[0] == r.position else None,
            r.practice_done,
            r.attention_failures,
            reported.get("R1"),
            reported.get("R2"),
            grounding.get("source"),
            r.seed,
        )


def page_rows(s: Session, scope: Scope) -> Iterator[Row]:
    grouped = _by_participant(
        s,
        scope,
        StudyTransition,
        StudyTransition.to_position,
        StudyTransition.page,
        StudyTransition.reason,
        StudyTransition.at,
        order=(StudyTransition.participant_id, StudyTransition.id),
    )
    for p in scope.participants:
        visits = grouped.get(p.id, [])
        for n, row in enumerate(visits):
            entered = utc(row.at)
            left = utc(visits[n + 1].at) if n + 1 < len(visits) else None
            seconds = (left - entered).total_seconds() if left and entered else None
            yield (
                p.code,
                n + 1,
                row.to_position,
                row.page,
                str(row.page).split("-")[0],
                row.reason,
                entered,
                left,
                seconds,
            )


# -- trials ------------------------------------------------------------------------------------
def trial_rows(s: Session, scope: Scope) -> Iterator[Row]:
    ids = {t.id for t in scope.trials}
    trials = {r.id: r for r in s.scalars(narrow(select(Trial), Trial.id, ids)) if r.id in ids}
    outcomes = {
        r.trial_id: r
        for r in s.scalars(narrow(select(OutcomeRow), OutcomeRow.trial_id, ids))
        if r.trial_id in ids
    }
    types: dict[int, Counter[str]] = {}
    for trial_id, kind, n in s.execute(
        narrow(
            select(RelationalEventRow.trial_id, RelationalEventRow.type, func.count()),
            RelationalEventRow.trial_id,
            ids,
        ).group_by(RelationalEventRow.trial_id, RelationalEventRow.type)
    ):
        types.setdefault(int(trial_id), Counter())[str(kind)] = int(n)
    for ref in scope.trials:
        t = trials[ref.id]
        o = outcomes.get(ref.id)
        kinds = types.get(ref.id, Counter())
        label = scope.info(ref.participant.study).labels.get(ref.condition or "")
        end = o.time if o is not None else t.time
        yield (
            ref.id,
            0.0,
            float(end),
            ref.participant.code,
            ref.phase,
            ref.condition,
            label,
            ref.strategy,
            ref.block,
            ref.index,
            ref.seed,
            t.status,
            t.status_reason,
            bool(o.success) if o is not None else None,
            o.reason if o is not None else None,
            float(o.time) if o is not None else None,
            kinds["inquire"] + kinds["instruct"],
            kinds["inquire"],
            kinds["instruct"],
            scope.counts["events"][ref.id],
            scope.counts["inputs"][ref.id],
            ref.replaces,
            t.replaced_by_id,
            t.replaced_by_id is not None,
            t.status == "invalid",
            float(t.paused_seconds or 0.0),
            utc(t.started_at),
            utc(t.ended_at),
        )


def _per_trial(s: Session, scope: Scope, table: str, query: Any, trial_column: Any):
    """Stream `query` trial by trial (skipping trials without rows)."""
    counts = scope.counts[table]
    conn = s.connection()  # Core rows: the ORM's row processing would double the cost
    for ref in scope.trials:
        if counts[ref.id]:
            yield ref, conn.execute(query.where(trial_column == ref.id))


def event_rows(s: Session, scope: Scope) -> Iterator[Row]:
    e = RelationalEventRow
    q = select(
        e.time, e.sender, e.receiver, e.type, e.weight, e.tick, e.position, e.text, e.strategy
    )
    q = q.order_by(e.tick, e.position, e.id)
    for ref, rows in _per_trial(s, scope, "events", q, e.trial_id):
        tid = ref.id
        for r in rows:
            yield (tid, *r)


def input_rows(s: Session, scope: Scope) -> Iterator[Row]:
    i = TrialInput
    q = select(
        i.tick,
        i.position,
        i.time,
        i.seq,
        i.source,
        i.kind,
        i.accepted,
        i.reason,
        i.payload,
        i.received_at,
    )
    q = q.order_by(i.tick, i.position, i.id)
    for ref, rows in _per_trial(s, scope, "inputs", q, i.trial_id):
        for r in rows:
            yield (ref.id, *r[:8], _json(r[8]), utc(r[9]))


def game_event_rows(s: Session, scope: Scope) -> Iterator[Row]:
    g = GameEventRow
    q = select(g.tick, g.position, g.time, g.kind, g.actor, g.data).order_by(
        g.tick, g.position, g.id
    )
    for ref, rows in _per_trial(s, scope, "game_events", q, g.trial_id):
        for r in rows:
            yield (ref.id, *r[:5], _json(r[5] or {}))


def window_rows(s: Session, scope: Scope) -> Iterator[Row]:
    w = TrustWindow
    q = select(w.robot, w.window, w.t_start, w.t_end, w.tick, w.posterior, w.level, w.data)
    q = q.order_by(w.window, w.robot)
    n = len(POSTERIOR_GRID)
    for ref, rows in _per_trial(s, scope, "windows", q, w.trial_id):
        for robot, k, t0, t1, tick, posterior, level, data in rows:
            data = data or {}
            post = [float(x) for x in posterior]
            if len(post) != n:
                raise ValueError(f"trial {ref.id} window {k}: posterior of {len(post)} points")
            yield (
                ref.id,
                robot,
                k,
                t0,
                t1,
                tick,
                *post,
                data.get("trust_mean"),
                level,
                data.get("autonomy"),
                data.get("derivative"),
                data.get("inflection"),
                data.get("period"),
                _joined(data.get("repair"), "none"),
                data.get("condition_window"),
                data.get("n_events"),
            )


def latent_rows(s: Session, scope: Scope) -> Iterator[Row]:
    lt = LatentTrustRow
    q = select(lt.robot, lt.window, lt.t_start, lt.t_end, lt.trust_mean, lt.trust_end, lt.data)
    q = q.order_by(lt.window, lt.robot)
    for ref, rows in _per_trial(s, scope, "latent_trust", q, lt.trial_id):
        for robot, k, t0, t1, mean, end, data in rows:
            data = data or {}
            yield (ref.id, robot, k, t0, t1, mean, end, data.get("model"), data.get("seed"))


def autonomy_rows(s: Session, scope: Scope) -> Iterator[Row]:
    a = AutonomyChange
    q = select(a.tick, a.time, a.robot, a.level, a.repair, a.source).order_by(a.tick, a.robot, a.id)
    for ref, rows in _per_trial(s, scope, "autonomy", q, a.trial_id):
        seen: Counter[tuple[int, str]] = Counter()
        for tick, time, robot, level, repair, source in rows:
            seen[(tick, robot)] += 1
            yield (
                ref.id,
                tick,
                time,
                robot,
                seen[(tick, robot)],
                level,
                _joined(repair, "none"),
                source,
            )


# -- answers, fits, trust ----------------------------------------------------------------------
def _scale(info: StudyInfo, kind: str, item: str) -> tuple[float | None, float | None]:
    found = info.scales.get((kind, item))
    return found if found is not None else (None, None)


def survey_rows(s: Session, scope: Scope) -> Iterator[Row]:
    a = SurveyAnswer
    grouped = _by_participant(
        s,
        scope,
        a,
        a.position,
        a.page,
        a.kind,
        a.condition,
        a.trial,
        a.item,
        a.value,
        a.numeric,
        a.at,
        order=(a.participant_id, a.position, a.trial, a.item, a.id),
    )
    for p in scope.participants:
        info = scope.info(p.study)
        for n, r in enumerate(grouped.get(p.id, []), start=1):
            robot = (
                TRUST_ITEMS.get(r.item)
                if r.kind in ("trust_survey", "trust_probe", "practice")
                else None
            )
            low, high = _scale(info, r.kind, r.item)
            yield (
                p.code,
                n,
                r.position,
                r.page,
                r.kind,
                r.condition,
                r.trial,
                r.item,
                robot,
                r.value,
                r.numeric,
                low,
                high,
                utc(r.at),
            )


def fit_rows(s: Session, scope: Scope) -> Iterator[Row]:
    wanted = {p.id: p for p in scope.participants}
    grounding = {
        int(pid): g
        for pid, g in s.execute(
            narrow(
                select(StudyParticipant.id, StudyParticipant.grounding),
                StudyParticipant.id,
                set(wanted),
            )
        )
        if pid in wanted
    }
    for p in scope.participants:
        g = grounding.get(p.id)
        if not g:
            continue
        fit = g.get("fit") or {}
        theta = g.get("theta") or {}
        for stat in STATISTICS:
            yield (
                p.code,
                stat,
                g.get("source"),
                theta.get(stat),
                (fit.get("theta") or {}).get(stat),
                (fit.get("se") or {}).get(stat),
                fit.get("converged"),
                fit.get("loglik"),
                g.get("n_commands"),
                g.get("reason"),
            )


def trust_rows(s: Session, scope: Scope) -> Iterator[Row]:
    """Reported trust per game per robot: what grounding fitted with, and the probes."""
    wanted = {p.id for p in scope.participants}
    reported = {
        int(pid): r or {}
        for pid, r in s.execute(
            narrow(
                select(StudyParticipant.id, StudyParticipant.reported_trust),
                StudyParticipant.id,
                wanted,
            )
        )
        if pid in wanted
    }
    probes: dict[tuple[int, str, str | None, int], dict[str, float]] = {}
    a = SurveyAnswer
    for pid, kind, cond, trial, item, numeric in s.execute(
        narrow(
            select(a.participant_id, a.kind, a.condition, a.trial, a.item, a.numeric),
            a.participant_id,
            wanted,
        ).where(a.kind.in_(("trust_probe", "practice")), a.item.in_(tuple(TRUST_ITEMS)))
    ):
        if pid in wanted and numeric is not None and trial is not None:
            key = (int(pid), "practice" if kind == "practice" else "main", cond, int(trial))
            probes.setdefault(key, {})[TRUST_ITEMS[item]] = float(numeric)
    for ref in scope.trials:
        low, high = scope.info(ref.participant.study).probe_scale
        probe = probes.get((ref.participant.id, ref.phase, ref.condition, ref.index))
        if probe is not None and len(probe) == len(ROBOTS):
            for robot in ROBOTS:
                g = (probe[robot] - low) / (high - low)
                yield (ref.id, robot, g, ref.participant.code, ref.phase, "probe")
        elif ref.phase == "practice" and reported.get(ref.participant.id):
            r = reported[ref.participant.id]
            for robot in ROBOTS:
                if robot in r:
                    yield (
                        ref.id,
                        robot,
                        float(r[robot]),
                        ref.participant.code,
                        ref.phase,
                        "survey",
                    )


# -- the analysis-ready table ------------------------------------------------------------------
def wide_conditions(scope: Scope) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """(condition ids, fluency items, TLX items) of the wide table: the protocol's, else seen."""
    conditions: list[str] = []
    fluency: list[str] = []
    tlx: list[str] = []
    for p in scope.participants:
        info = scope.info(p.study)
        for bag, new in ((conditions, info.conditions), (fluency, info.fluency), (tlx, info.tlx)):
            bag += [x for x in new if x not in bag]
    if not conditions:
        conditions = sorted({t.condition for t in scope.trials if t.condition})
    return tuple(conditions), tuple(fluency), tuple(tlx)


def wide_rows(s: Session, scope: Scope) -> Iterator[Row]:
    conditions, fluency, tlx = wide_conditions(scope)
    a = SurveyAnswer
    answers: dict[int, dict[tuple[str, str | None, str], float | str]] = {}
    wanted = {p.id for p in scope.participants}
    for pid, kind, cond, item, value, numeric in s.execute(
        narrow(
            select(a.participant_id, a.kind, a.condition, a.item, a.value, a.numeric),
            a.participant_id,
            wanted,
        ).where(a.kind.in_(("fluency", "nasa_tlx", "preference")))
    ):
        if pid in wanted:
            answers.setdefault(int(pid), {})[(kind, cond, item)] = (
                numeric if numeric is not None else value
            )
    status = {
        int(i): (st, _joined(order))
        for i, st, order in s.execute(
            narrow(
                select(
                    StudyParticipant.id, StudyParticipant.status, StudyParticipant.condition_order
                ),
                StudyParticipant.id,
                wanted,
            )
        )
        if i in wanted
    }
    ids = {t.id for t in scope.trials}
    outcomes = {
        int(t): (bool(ok), float(time), int(n))
        for t, ok, time, n in s.execute(
            narrow(
                select(
                    OutcomeRow.trial_id, OutcomeRow.success, OutcomeRow.time, OutcomeRow.n_commands
                ),
                OutcomeRow.trial_id,
                ids,
            )
        )
    }
    statuses = dict(s.execute(narrow(select(Trial.id, Trial.status), Trial.id, ids)).all())
    by_participant: dict[int, list[TrialRef]] = {}
    for t in scope.trials:
        by_participant.setdefault(t.participant.id, []).append(t)
    for p in scope.participants:
        st, order = status[p.id]
        mine = answers.get(p.id, {})
        pref = next((v for (k, _, _), v in mine.items() if k == "preference"), None)
        row: list[Any] = [p.code, st, order, pref]
        for c in conditions:
            games = [
                outcomes[t.id]
                for t in by_participant.get(p.id, [])
                if t.phase == "main"
                and t.condition == c
                and t.id in outcomes
                and statuses.get(t.id) == "ended"
            ]
            wins = [g for g in games if g[0]]
            row += [
                len(games),
                len(wins),
                len(wins) / len(games) if games else None,
                sum(g[1] for g in wins) / len(wins) if wins else None,
                sum(g[2] for g in games) / len(games) if games else None,
            ]
            row += [mine.get(("fluency", c, item)) for item in fluency]
            row += [mine.get(("nasa_tlx", c, item)) for item in tlx]
        yield tuple(row)


def scope_wide_table(scope: Scope):
    return wide_table(*wide_conditions(scope))


__all__ = [
    "ParticipantRef",
    "Scope",
    "StudyInfo",
    "TrialRef",
    "autonomy_rows",
    "event_rows",
    "fit_rows",
    "game_event_rows",
    "input_rows",
    "latent_rows",
    "load_scope",
    "page_rows",
    "participant_rows",
    "scope_wide_table",
    "studies_in",
    "survey_rows",
    "trial_rows",
    "trust_rows",
    "utc",
    "wide_rows",
    "window_rows",
]
