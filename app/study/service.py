"""The study on the live server: participants, their place, answers, trials, grounding.

The pure rules live in `app.study.flow` (pages, positions, validation), `app.study.grounding`
and `app.autonomy`; this module stores their results. Every write runs in the live writer's
thread (`manager.writer.run_sync`), so writes of the study and of the trial rooms are serialised
and each is one transaction: a participant's move and its answers are committed together, or
not at all. Per participant an asyncio lock keeps two requests of the same participant (a
double click, two tabs) from interleaving.
"""

from __future__ import annotations

import asyncio
import secrets
import time
from collections import defaultdict, deque
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.autonomy.loop import LoopState
from app.data.models import (
    LIVE_STATUSES,
    OutcomeRow,
    ParticipantSession,
    RelationalEventRow,
    Trial,
    TrialStatus,
    TrustWindow,
)
from app.data.study_models import (
    ParticipantStatus,
    StudyParticipant,
    StudyTransition,
    StudyTrial,
    SurveyAnswer,
)
from app.live.manager import LiveManager
from app.study import controller as study_controller
from app.study.flow import (
    Assignment,
    Flow,
    FlowError,
    FlowState,
    Page,
    PageKind,
    choose_order_row,
    completion_code,
    condition_orders,
    make_assignment,
)
from app.study.grounding import ground
from app.study.protocol import Protocol
from app.trust.design import TrialLog
from app.trust.events import RelationalEvent

CLOSED = (str(TrialStatus.ENDED), str(TrialStatus.INVALID), str(TrialStatus.INTERRUPTED))


def _now() -> datetime:
    return datetime.now(UTC)


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


@dataclass(frozen=True)
class ParticipantView:
    """What a request needs of a participant: their flow and state (read-only snapshot)."""

    id: int
    code: str
    session_id: int | None
    flow: Flow
    state: FlowState
    assignment: Assignment
    params: dict[str, str]
    completion_code: str
    reported_trust: dict[str, float] | None
    grounding: dict[str, Any] | None
    status: str

    @property
    def page(self) -> Page:
        return self.flow.page(self.state)

    @property
    def url(self) -> str:
        return self.flow.url(self.code, self.state)


class UnknownParticipant(FlowError):
    status = 404


class StudyService:
    def __init__(self, protocol: Protocol, manager: LiveManager) -> None:
        self.protocol = protocol
        self.manager = manager
        self.study = protocol.name
        self._locks: defaultdict[str, asyncio.Lock] = defaultdict(asyncio.Lock)
        self._entry_lock = asyncio.Lock()
        self._entries: deque[float] = deque()

    def lock(self, code: str) -> asyncio.Lock:
        return self._locks[code]

    # -- limits --------------------------------------------------------------------------------
    def admit(self) -> bool:
        """Whether a newcomer may enter now (at most `max_entries_per_minute`)."""
        now = time.monotonic()
        while self._entries and self._entries[0] < now - 60.0:
            self._entries.popleft()
        if len(self._entries) >= self.protocol.limits.max_entries_per_minute:
            return False
        self._entries.append(now)
        return True

    def full(self) -> bool:
        """Whether the study's live trials are at `max_live_trials`."""
        live = sum(
            1
            for room in self.manager.rooms.values()
            if room.kind in ("practice", "main") and room.status in LIVE_STATUSES
        )
        return live >= self.protocol.limits.max_live_trials

    # -- reading -------------------------------------------------------------------------------
    def _view(self, row: StudyParticipant) -> ParticipantView:
        flow = Flow(self.protocol, row.condition_order)
        state = FlowState(
            position=row.position,
            practice_started=row.practice_started,
            practice_done=row.practice_done,
            practice_probed=row.practice_probed,
            attention_failures=row.attention_failures,
            excluded=row.excluded,
        )
        return ParticipantView(
            id=row.id,
            code=row.code,
            session_id=row.session_id,
            flow=flow,
            state=state,
            assignment=Assignment.from_dict(row.assignment),
            params=dict(row.params or {}),
            completion_code=row.completion_code,
            reported_trust=row.reported_trust,
            grounding=row.grounding,
            status=row.status,
        )

    def participant(self, code: str) -> ParticipantView:
        if not isinstance(code, str) or not 8 <= len(code) <= 64:
            raise UnknownParticipant("no such participant: check the link you were given")
        with self.manager.sessions() as s:
            row = s.scalar(
                select(StudyParticipant).where(
                    StudyParticipant.code == code, StudyParticipant.study == self.study
                )
            )
            if row is None:
                raise UnknownParticipant("no such participant: check the link you were given")
            return self._view(row)

    # -- entry ---------------------------------------------------------------------------------
    def _order_counts(self, s: Session) -> tuple[list[int], list[int]]:
        rows = len(condition_orders(self.protocol))
        completed, active = [0] * rows, [0] * rows
        horizon = _now() - timedelta(minutes=self.protocol.main.dropout_after_minutes)
        for order_row, status, updated in s.execute(
            select(
                StudyParticipant.order_row, StudyParticipant.status, StudyParticipant.updated_at
            ).where(StudyParticipant.study == self.study)
        ):
            if not 0 <= order_row < rows:
                continue
            if status == ParticipantStatus.COMPLETED:
                completed[order_row] += 1
            elif status == ParticipantStatus.ACTIVE and _aware(updated) >= horizon:
                active[order_row] += 1
        return completed, active

    async def enter(self, params: dict[str, str], *, seed: int | None = None) -> ParticipantView:
        """A newcomer (or a returning PROLIFIC_PID): their participant, created if new.

        `seed` (default: a random one) seeds the newcomer's assignment; simulated studies pass
        one so that they can be reproduced.
        """
        pid = params.get("PROLIFIC_PID")

        def run() -> ParticipantView:
            with self.manager.sessions.begin() as s:
                if pid is not None:
                    row = s.scalar(
                        select(StudyParticipant).where(
                            StudyParticipant.study == self.study,
                            StudyParticipant.prolific_pid == pid,
                        )
                    )
                    if row is not None:
                        return self._view(row)
                completed, active = self._order_counts(s)
                order_row = choose_order_row(len(completed), completed, active)
                drawn = secrets.randbelow(2**31 - 1) if seed is None else int(seed)
                assignment = make_assignment(self.protocol, drawn, order_row)
                code = secrets.token_urlsafe(16)
                session = ParticipantSession(
                    code=code, kind="study", external_id=pid, data={"study": self.study}
                )
                s.add(session)
                s.flush()
                row = StudyParticipant(
                    code=code,
                    session_id=session.id,
                    study=self.study,
                    seed=drawn,
                    order_row=order_row,
                    condition_order=list(assignment.condition_order),
                    assignment=assignment.to_dict(),
                    position=0,
                    practice_started=0,
                    practice_done=0,
                    practice_probed=0,
                    attention_failures=0,
                    excluded=False,
                    status=ParticipantStatus.ACTIVE,
                    params=dict(params),
                    prolific_pid=pid,
                    completion_code=completion_code(self.protocol, secrets.token_bytes(8)),
                    created_at=_now(),
                    updated_at=_now(),
                )
                s.add(row)
                s.flush()
                s.add(
                    StudyTransition(
                        participant_id=row.id,
                        from_position=None,
                        to_position=0,
                        page=Flow(self.protocol, row.condition_order).pages[0].slug,
                        reason="entered",
                        at=_now(),
                    )
                )
                return self._view(row)

        async with self._entry_lock:
            return await self.manager.writer.run_sync(run)

    # -- moving --------------------------------------------------------------------------------
    async def save(
        self,
        p: ParticipantView,
        new: FlowState,
        *,
        reason: str,
        answers: dict[str, int | str] | None = None,
        extra: dict[str, Any] | None = None,
        trial: int | None = None,
    ) -> ParticipantView:
        """Store the participant's new state (and the answers of the page they left)."""
        page = p.page
        flow = p.flow

        def run() -> ParticipantView:
            with self.manager.sessions.begin() as s:
                row = s.get(StudyParticipant, p.id)
                assert row is not None
                if row.position != p.state.position:  # someone else moved first
                    raise FlowError("this page was already submitted; nothing was saved")
                now = _now()
                for item, value in (answers or {}).items():
                    numeric = float(value) if isinstance(value, int | float) else None
                    s.add(
                        SurveyAnswer(
                            participant_id=row.id,
                            position=p.state.position,
                            page=page.slug,
                            kind=page.kind.value,
                            condition=page.condition,
                            trial=trial if trial is not None else page.trial,
                            item=item,
                            value=str(value),
                            numeric=numeric,
                            at=now,
                        )
                    )
                for key, value in (extra or {}).items():
                    setattr(row, key, value)
                if new.position != row.position:
                    s.add(
                        StudyTransition(
                            participant_id=row.id,
                            from_position=row.position,
                            to_position=new.position,
                            page=flow.pages[new.position].slug,
                            reason=reason,
                            at=now,
                        )
                    )
                row.position = new.position
                row.practice_started = new.practice_started
                row.practice_done = new.practice_done
                row.practice_probed = new.practice_probed
                row.attention_failures = new.attention_failures
                row.excluded = new.excluded
                row.updated_at = now
                if new.position == flow.debrief and row.status == ParticipantStatus.ACTIVE:
                    cut_short = (
                        new.excluded and self.protocol.attention_checks.on_exclusion == "end"
                    )
                    row.status = (
                        ParticipantStatus.EXCLUDED if cut_short else ParticipantStatus.COMPLETED
                    )
                    row.completed_at = now
                return self._view(row)

        return await self.manager.writer.run_sync(run)

    # -- trials --------------------------------------------------------------------------------
    def _slot(self, p: ParticipantView) -> tuple[str, int, str | None, int]:
        """(phase, index, condition, seed) of the trial the current page plays."""
        page = p.page
        a = p.assignment
        if page.kind is PageKind.PRACTICE:
            index = p.state.practice_started
            return "practice", index, None, a.practice_seeds[index - 1]
        assert page.kind is PageKind.TRIAL and page.condition is not None and page.trial
        return "main", page.trial, page.condition, a.trial_seeds[page.condition][page.trial - 1]

    def current_trial(self, p: ParticipantView) -> tuple[StudyTrial, Trial] | None:
        _, index, _, _ = self._slot(p)
        with self.manager.sessions() as s:
            st = s.scalar(
                select(StudyTrial).where(
                    StudyTrial.participant_id == p.id,
                    StudyTrial.position == p.state.position,
                    StudyTrial.index == index,
                )
            )
            if st is None:
                return None
            trial = s.get(Trial, st.trial_id)
            assert trial is not None
            while trial.replaced_by_id is not None:  # restart policy 'replace'
                nxt = s.get(Trial, trial.replaced_by_id)
                assert nxt is not None
                trial = nxt
            s.expunge_all()
            return st, trial

    async def ensure_trial(self, p: ParticipantView) -> Trial:
        """The trial of the current trial page, created on first visit."""
        found = self.current_trial(p)
        if found is not None:
            return found[1]
        phase, index, condition, seed = self._slot(p)
        kwargs: dict[str, Any] = {
            "seed": seed,
            "settings": self.protocol.game,
            "session_id": p.session_id,
            "kind": phase,
            "label": f"{p.code[:8]}:{phase}:{condition or 'practice'}:{index}",
        }
        strategy = None
        if phase == "practice":
            kwargs["autonomy"] = dict(p.assignment.practice_autonomy)
        else:
            assert condition is not None
            strategy = self.protocol.condition(condition).strategy
            config = self._main_config(p, condition, index, strategy)
            loop = study_controller.build_loop(config)
            kwargs["autonomy"] = {r: d.autonomy for r, d in loop.start.items()}
            if strategy == "trust_preserved":
                kwargs["repair"] = {r: sorted(d.repair) for r, d in loop.start.items()}
            kwargs["controller"] = study_controller.NAME
            kwargs["controller_config"] = config
        room = await self.manager.create_trial(**kwargs)
        block = p.page.block

        def link() -> None:
            with self.manager.sessions.begin() as s:
                s.add(
                    StudyTrial(
                        participant_id=p.id,
                        trial_id=room.trial_id,
                        phase=phase,
                        position=p.state.position,
                        index=index,
                        condition=condition,
                        strategy=strategy,
                        block=block,
                        seed=seed,
                        created_at=_now(),
                    )
                )
                row = s.get(StudyParticipant, p.id)
                assert row is not None
                row.updated_at = _now()

        await self.manager.writer.run_sync(link)
        found = self.current_trial(p)
        assert found is not None
        return found[1]

    def _main_config(
        self, p: ParticipantView, condition: str, index: int, strategy: str
    ) -> dict[str, Any]:
        grounding = p.grounding or {}
        theta = grounding.get("theta") or dict(self.protocol.trust.theta_pop)
        reported = p.reported_trust or {"R1": 0.5, "R2": 0.5}
        state = self._carry_over(p, condition, index)
        return study_controller.controller_config(
            strategy=strategy,
            theta=theta,
            reported=reported,
            trust=self.protocol.trust,
            autonomy=self.protocol.autonomy_for(condition),
            state=state,
            trial=f"{condition}{index}",
        )

    def _carry_over(self, p: ParticipantView, condition: str, index: int) -> LoopState:
        """The state the condition's previous trial ended with (empty for its first trial)."""
        if index <= 1:
            return LoopState()
        with self.manager.sessions() as s:
            prev = s.scalar(
                select(StudyTrial).where(
                    StudyTrial.participant_id == p.id,
                    StudyTrial.condition == condition,
                    StudyTrial.index == index - 1,
                )
            )
            if prev is None:
                return LoopState(trials=index - 1)
            trial_id = prev.trial_id
            trial = s.get(Trial, trial_id)
            while trial is not None and trial.replaced_by_id is not None:
                trial = s.get(Trial, trial.replaced_by_id)
            if trial is None:
                return LoopState(trials=index - 1)
            posterior: dict[str, list[float]] = {}
            detector: dict[str, dict[str, Any]] = {}
            trials = index - 1
            for robot in ("R1", "R2"):
                w = s.scalar(
                    select(TrustWindow)
                    .where(TrustWindow.trial_id == trial.id, TrustWindow.robot == robot)
                    .order_by(TrustWindow.window.desc())
                    .limit(1)
                )
                if w is None:
                    continue
                posterior[robot] = [float(x) for x in w.posterior]
                data = w.data or {}
                detector[robot] = dict(data.get("carry") or {})
                trials = int(data.get("trials_in_condition", trials))
            return LoopState(
                trials=trials,
                posterior=posterior if len(posterior) == 2 else None,
                detector=detector,
            )

    def trial_closed(self, trial: Trial) -> bool:
        return trial.status in CLOSED

    # -- grounding -----------------------------------------------------------------------------
    def practice_logs(self, p: ParticipantView) -> list[TrialLog]:
        logs = []
        with self.manager.sessions() as s:
            rows = s.scalars(
                select(StudyTrial)
                .where(StudyTrial.participant_id == p.id, StudyTrial.phase == "practice")
                .order_by(StudyTrial.index)
            ).all()
            for st in rows:
                trial = s.get(Trial, st.trial_id)
                while trial is not None and trial.replaced_by_id is not None:
                    trial = s.get(Trial, trial.replaced_by_id)
                if trial is None or trial.status != str(TrialStatus.ENDED):
                    continue  # only completed practice trials are fitted
                outcome = s.scalar(select(OutcomeRow).where(OutcomeRow.trial_id == trial.id))
                end = outcome.time if outcome is not None else trial.time
                events = tuple(
                    RelationalEvent(e.time, e.sender, e.receiver, e.type, e.weight)
                    for e in s.scalars(
                        select(RelationalEventRow)
                        .where(RelationalEventRow.trial_id == trial.id)
                        .order_by(RelationalEventRow.tick, RelationalEventRow.position)
                    )
                )
                logs.append(TrialLog(f"practice{st.index}", 0.0, float(end), events))
        return logs

    def practice_probes(self, p: ParticipantView) -> dict[str, dict[str, float]]:
        """The trust reported after each practice trial (practice probe), scaled to [0, 1]."""
        s = self.protocol.trust_probe
        out: dict[str, dict[str, float]] = {}
        with self.manager.sessions() as db:
            for trial, item, value in db.execute(
                select(SurveyAnswer.trial, SurveyAnswer.item, SurveyAnswer.numeric).where(
                    SurveyAnswer.participant_id == p.id,
                    SurveyAnswer.kind == PageKind.PRACTICE.value,
                    SurveyAnswer.item.in_(("r1", "r2")),
                )
            ):
                g = (float(value) - s.min) / (s.max - s.min)
                out.setdefault(f"practice{trial}", {})[item.upper()] = g
        return {t: g for t, g in out.items() if len(g) == 2}

    def ground(self, p: ParticipantView, reported: dict[str, float]) -> dict[str, Any]:
        per_trial = self.practice_probes(p) if self.protocol.trust_probe.in_practice else None
        result = ground(self.practice_logs(p), reported, self.protocol.trust, per_trial=per_trial)
        return result.to_dict()

    # -- summaries (bots, dashboard) ---------------------------------------------------------------
    def summary(self, p: ParticipantView) -> dict[str, Any]:
        with self.manager.sessions() as s:
            trials = []
            for st in s.scalars(
                select(StudyTrial).where(StudyTrial.participant_id == p.id).order_by(StudyTrial.id)
            ):
                trial = s.get(Trial, st.trial_id)
                while trial is not None and trial.replaced_by_id is not None:
                    trial = s.get(Trial, trial.replaced_by_id)
                assert trial is not None
                outcome = s.scalar(select(OutcomeRow).where(OutcomeRow.trial_id == trial.id))
                n_windows = s.scalar(
                    select(func.count())
                    .select_from(TrustWindow)
                    .where(TrustWindow.trial_id == trial.id)
                )
                trials.append(
                    {
                        "phase": st.phase,
                        "condition": st.condition,
                        "index": st.index,
                        "seed": st.seed,
                        "status": trial.status,
                        "success": outcome.success if outcome is not None else None,
                        "duration": outcome.time if outcome is not None else None,
                        "commands": outcome.n_commands if outcome is not None else None,
                        "windows": int(n_windows or 0),
                    }
                )
        return {
            "code": p.code,
            "status": p.status,
            "condition_order": list(p.assignment.condition_order),
            "position": p.state.position,
            "page": p.page.slug,
            "grounding": p.grounding,
            "trials": trials,
        }


__all__ = ["ParticipantView", "StudyService", "UnknownParticipant"]
