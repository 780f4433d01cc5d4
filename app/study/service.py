"""The study on the live server: participants, their place, answers, trials, grounding.

The pure rules live in `app.study.flow` (pages, positions, validation, status, trial slots),
`app.study.grounding` and `app.autonomy`; the queries in `app.data.repositories.study`; this
module stores their results. Every write runs in the live writer's thread
(`manager.writer.run_sync`), so writes of the study and of the trial rooms are serialised and
each is one transaction: a participant's move and its answers are committed together, or not at
all. Reads run in the manager's reader threads and the grounding fit in its worker process, so
none of them stalls the rooms' ticks. Per participant a lock keeps two requests of the
same participant (a double click, two tabs) from interleaving.

With several workers on one PostgreSQL database (``hosting.mode = "shared"``, docs/deploy.md)
every limit and lock here holds across them: the participant lock is a cluster-wide lock
(`LiveManager.lock`), the counterbalancing draw and the entry rate are decided inside the entry
transaction under an advisory lock on the study, and the live-trial cap counts the database's
trials under the study's capacity lock.
"""

from __future__ import annotations

import asyncio
import contextlib
import secrets
import time
from collections import deque
from collections.abc import Mapping
from datetime import timedelta
from typing import Any

from sqlalchemy.orm import Session

from app.constants import PARTICIPANT_CODE_BYTES, SEED_MAX, TOKEN_MAX_LENGTH, TOKEN_MIN_LENGTH
from app.data.base import utcnow
from app.data.models import LIVE_STATUSES, Trial, TrustWindow
from app.data.repositories import study as study_repo
from app.data.repositories import trials as trials_repo
from app.data.study_models import (
    TRIAL_PHASES,
    ParticipantStatus,
    StudyParticipant,
    StudyTrial,
)
from app.i18n import N_
from app.live.hosting.leases import xact_lock
from app.live.manager import LiveManager
from app.study.crowdsourcing import outcome_code
from app.study.deadlines import expiry
from app.study.flow import (
    Flow,
    FlowError,
    FlowState,
    Submission,
    choose_label_row,
    choose_order_row,
    completion_code,
    condition_orders,
    make_assignment,
)
from app.study.grounding import ground
from app.study.participant import ParticipantView, UnknownParticipant, participant_view
from app.study.practice import (
    practice_games,
    practice_logs,
    practice_probes,
    reads_idle_time,
    with_idle_time,
)
from app.study.protocol import Protocol
from app.study.trials import StudyTrials, trial_closed

STUDY_TRIAL_KINDS = TRIAL_PHASES
#: the transition of a participation ended by the ``end`` disconnect policy
DISCONNECT_END = "disconnected: ended by the disconnect policy"


class NotAdmitted(Exception):
    """More newcomers entered the study in the last minute than `max_entries_per_minute`."""


class StudyService:
    def __init__(self, protocol: Protocol, manager: LiveManager) -> None:
        self.protocol = protocol
        self.manager = manager
        self.study = protocol.name
        self.record: Any = None  # the study's record (app.console.studies.StudyRecord), if any
        self.trials = StudyTrials(protocol, manager)
        self._entry_lock = asyncio.Lock()
        self._entries: deque[float] = deque()

    def lock(self, code: str) -> contextlib.AbstractAsyncContextManager[None]:
        """The participant's lock: one request of theirs at a time (on every worker)."""
        return self.manager.lock("participant", f"{self.study}:{code}")

    @property
    def _shared(self) -> bool:
        return bool(getattr(self.manager, "shared", False))

    # -- limits --------------------------------------------------------------------------------
    def admit(self) -> bool:
        """Whether a newcomer may enter now (at most `max_entries_per_minute`).

        Under shared hosting this is decided in :meth:`enter`'s transaction instead, from the
        database (every worker's entries), and this returns True."""
        if self._shared:
            return True
        now = time.monotonic()
        while self._entries and self._entries[0] < now - 60.0:
            self._entries.popleft()
        if len(self._entries) >= self.protocol.limits.max_entries_per_minute:
            return False
        self._entries.append(now)
        return True

    def full(self) -> bool:
        """Whether the study's live trials are at `max_live_trials` (this process's rooms)."""
        live = sum(
            1
            for room in self.manager.rooms.values()
            if room.kind in STUDY_TRIAL_KINDS and room.status in LIVE_STATUSES
        )
        return live >= self.protocol.limits.max_live_trials

    async def is_full(self) -> bool:
        """:meth:`full`; under shared hosting counted in the database (every worker's trials of
        this study)."""
        if not self._shared:
            return self.full()

        def count(s: Session) -> int:
            return study_repo.live_trial_count(s, self.study)

        return await self.manager.read(count) >= self.protocol.limits.max_live_trials

    async def trial_for_page(self, p: ParticipantView) -> Trial | None:
        """The trial of the participant's trial page, created on their first visit; None when
        the study is at `max_live_trials` (the check and the creation are one step on every
        worker: the study's capacity lock)."""
        found = await self.current_trial(p)
        if found is not None and not self.trials.unplayed_practice(p, found[1]):
            return found[1]
        # a new game, or a fresh one for a practice game that expired unplayed
        async with self.manager.lock("capacity", self.study):
            if await self.is_full():
                return None
            return await self.ensure_trial(p)

    # -- reading -------------------------------------------------------------------------------
    async def participant(self, code: str) -> ParticipantView:
        if not isinstance(code, str) or not TOKEN_MIN_LENGTH <= len(code) <= TOKEN_MAX_LENGTH:
            raise UnknownParticipant(N_("no such participant: check the link you were given"))

        def query(s: Session) -> ParticipantView | None:
            row = study_repo.participant_by_code(s, self.study, code)
            return participant_view(self.protocol, row) if row is not None else None

        found = await self.manager.read(query)
        if found is None:
            raise UnknownParticipant(N_("no such participant: check the link you were given"))
        return found

    # -- entry ---------------------------------------------------------------------------------
    def consent(self, form: Mapping[str, str]) -> Submission:
        """The consent page's form checked (AnswerError without agreement); stores nothing."""
        first = Flow(self.protocol, condition_orders(self.protocol)[0])
        return first.submit(FlowState(), 0, form)

    async def returning(self, pid: str) -> ParticipantView | None:
        """The participant of recruitment id `pid`, if they have entered before."""

        def query(s: Session) -> ParticipantView | None:
            row = study_repo.participant_by_pid(s, self.study, pid)
            return participant_view(self.protocol, row) if row is not None else None

        return await self.manager.read(query)

    async def earlier_study(self, pid: str | None) -> str | None:
        """The first of `admission.exclude_studies` in which recruitment id `pid` took part."""
        names = [n for n in self.protocol.admission.exclude_studies if n != self.study]
        if pid is None or not names:
            return None

        def query(s: Session) -> str | None:
            found = study_repo.studies_with_pid(s, names, pid)
            return next((n for n in names if n in found), None)

        return await self.manager.read(query)

    async def log_refused_return(self, p: ParticipantView, reason: str) -> None:
        """Note, in the participant's transitions, a return attempt that was turned away."""
        position = p.state.position

        def run() -> None:
            with self.manager.sessions.begin() as s:
                study_repo.add_transition(
                    s, p.id, from_position=position, to_position=position,
                    page=p.page.slug, reason=reason[:64], at=utcnow(),
                )  # fmt: skip

        await self.manager.writer.run_sync(run)

    async def enter(
        self,
        params: dict[str, str],
        *,
        seed: int | None = None,
        consent: Mapping[str, str] | None = None,
        admit: bool = False,
        device: Any = None,
    ) -> ParticipantView:
        """A newcomer (or a returning PROLIFIC_PID): their participant, created if new.

        `seed` (default: a random one) seeds the newcomer's assignment; simulated studies pass
        one so that they can be reproduced. With `consent` (the consent page's form) the
        newcomer is created and their consent stored in one transaction, so nobody who has not
        consented holds a counterbalancing row or is a participant anywhere; a form without
        agreement raises `AnswerError` and stores nothing. With `admit` (a visitor's consent),
        under shared hosting, a newcomer beyond `max_entries_per_minute` (counted over every
        worker) raises `NotAdmitted` and nothing is stored. `device` (an admission check's
        `app.study.admission.DeviceReport`) is stored with the consent as an ``admission``
        interaction event (window size, round trip).
        """
        pid = params.get("PROLIFIC_PID")
        protocol = self.protocol
        agreed = self.consent(consent) if consent is not None else None

        shared = self._shared and admit

        def run() -> ParticipantView:
            with self.manager.sessions.begin() as s:
                # every worker draws the counterbalancing row and counts entries in turn
                xact_lock(s, "entry", self.study)
                if pid is not None:
                    row = study_repo.participant_by_pid(s, self.study, pid)
                    if row is not None:
                        return participant_view(protocol, row)
                if (
                    shared
                    and self._entries_last_minute(s) >= protocol.limits.max_entries_per_minute
                ):
                    raise NotAdmitted("more newcomers this minute than the study admits")
                horizon = utcnow() - timedelta(minutes=protocol.main.dropout_after_minutes)
                completed, active = study_repo.order_counts(
                    s, self.study, len(condition_orders(protocol)), active_since=horizon
                )
                order_row = choose_order_row(len(completed), completed, active)
                labels_load = study_repo.label_counts(
                    s, self.study, order_row, len(protocol.main.conditions), active_since=horizon
                )
                drawn = secrets.randbelow(SEED_MAX) if seed is None else int(seed)
                assignment = make_assignment(
                    protocol, drawn, order_row, choose_label_row(labels_load)
                )
                row = study_repo.insert_participant(
                    s,
                    study=self.study,
                    code=secrets.token_urlsafe(PARTICIPANT_CODE_BYTES),
                    seed=drawn,
                    order_row=order_row,
                    assignment=assignment.to_dict(),
                    condition_order=assignment.condition_order,
                    params=params,
                    completion_code=completion_code(protocol, secrets.token_bytes(8)),
                    first_page=Flow(protocol, assignment.condition_order).pages[0].slug,
                )
                if agreed is not None:
                    self._store_move(
                        s, row, participant_view(protocol, row), agreed.state,
                        reason="submitted consent", answers=agreed.answers,
                    )  # fmt: skip
                if device is not None:
                    study_repo.add_interaction(
                        s, row.id, position=0, page="consent", kind="admission",
                        value=device.rtt_ms, width=device.width, height=device.height,
                        at=utcnow(),
                    )  # fmt: skip
                return participant_view(protocol, row)

        async with self._entry_lock:
            return await self.manager.writer.run_sync(run)

    def _entries_last_minute(self, s: Session) -> int:
        since = utcnow() - timedelta(seconds=60)
        return study_repo.entries_since(s, self.study, since)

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

        def run() -> ParticipantView:
            with self.manager.sessions.begin() as s:
                row = study_repo.participant(s, p.id)
                assert row is not None
                if row.position != p.state.position:  # someone else moved first
                    raise FlowError(N_("this page was already submitted; nothing was saved"))
                self._store_move(
                    s, row, p, new, reason=reason, answers=answers, extra=extra, trial=trial
                )
                return participant_view(self.protocol, row)

        return await self.manager.writer.run_sync(run)

    @staticmethod
    def _store_move(
        s: Session,
        row: StudyParticipant,
        p: ParticipantView,
        new: FlowState,
        *,
        reason: str,
        answers: dict[str, int | str] | None = None,
        extra: dict[str, Any] | None = None,
        trial: int | None = None,
    ) -> None:
        """Write a participant's move from `p`'s page to `new` (in the caller's transaction)."""
        page = p.page
        flow = p.flow
        status = flow.status(new)
        now = utcnow()
        study_repo.add_answers(
            s,
            row.id,
            position=p.state.position,
            page=page.slug,
            kind=page.kind.value,
            condition=page.condition,
            trial=trial if trial is not None else page.trial,
            answers=answers or {},
            at=now,
        )
        if extra:
            study_repo.set_trust_report(s, row.id, **extra)
        if new.position != row.position:
            study_repo.add_transition(
                s,
                row.id,
                from_position=row.position,
                to_position=new.position,
                page=flow.pages[new.position].slug,
                reason=reason,
                at=now,
            )
        study_repo.record_move(
            s,
            row.id,
            position=new.position,
            practice_started=new.practice_started,
            practice_done=new.practice_done,
            practice_probed=new.practice_probed,
            attention_failures=new.attention_failures,
            excluded=new.excluded,
            at=now,
        )
        if status is not None and row.status == ParticipantStatus.ACTIVE:
            study_repo.finish_participant(s, row.id, status, at=now)
        outcome = flow.outcome(new)
        if outcome is not None and row.outcome is None:
            code = outcome_code(flow.protocol, outcome, row.completion_code)
            study_repo.set_outcome(s, row.id, outcome=outcome, outcome_code=code)

    async def visitor_outcome(self, outcome: str, reason: str) -> None:
        """Count a visitor turned away before consent (no identifier of theirs is stored)."""

        def run() -> None:
            with self.manager.sessions.begin() as s:
                study_repo.add_visitor_outcome(s, study=self.study, outcome=outcome, reason=reason)

        await self.manager.writer.run_sync(run)

    async def log_interactions(self, p: ParticipantView, events: list[Any]) -> int:
        """Store a batch of the participant's interaction events (one transaction)."""
        page = p.page.slug
        position = p.state.position

        def run() -> int:
            with self.manager.sessions.begin() as s:
                now = utcnow()
                for e in events:
                    study_repo.add_interaction(
                        s, p.id, position=position, page=page, kind=e.kind, tick=e.tick,
                        value=e.value, width=e.width, height=e.height, client_ms=e.t, at=now,
                    )  # fmt: skip
            return len(events)

        return await self.manager.writer.run_sync(run)

    # -- dropouts ------------------------------------------------------------------------------
    def _horizon(self) -> Any:
        return utcnow() - timedelta(minutes=self.protocol.main.dropout_after_minutes)

    def expired(self, p: ParticipantView) -> str | None:
        """Why the participant has timed out now (idle, session or page limit), or None."""
        return expiry(self.protocol, p, utcnow())

    async def time_out_idle(self, code: str | None = None) -> list[str]:
        """Every active participant (or only `code`) past the dropout horizon or a time limit
        ends with outcome ``timed_out`` (status dropped, a transition naming the limit);
        their codes."""
        protocol = self.protocol
        limits = protocol.time_limits
        any_limit = limits.session_minutes is not None or any(
            v is not None for v in limits.pages.model_dump().values()
        )

        def run() -> list[str]:
            with self.manager.sessions.begin() as s:
                xact_lock(s, "timeout", self.study)
                # with only the dropout horizon, the database narrows it down
                seen_before = None if any_limit else self._horizon()
                done = []
                now = utcnow()
                for row in study_repo.active_participants(
                    s, self.study, seen_before=seen_before, code=code
                ):
                    view = participant_view(protocol, row)
                    reason = expiry(protocol, view, now)
                    if reason is None:
                        continue
                    study_repo.add_transition(
                        s, row.id, from_position=row.position, to_position=row.position,
                        page=view.page.slug, reason=reason[:64], at=now,
                    )  # fmt: skip
                    study_repo.drop_participant(
                        s, row.id, outcome="timed_out",
                        outcome_code=outcome_code(protocol, "timed_out", row.completion_code),
                        at=now,
                    )  # fmt: skip
                    done.append(row.code)
                return done

        return await self.manager.writer.run_sync(run)

    async def end_after_disconnect(self, trial_id: int, outcome: str) -> str | None:
        """The participant of trial `trial_id`, if still taking part and that trial is their
        current page's, ends with `outcome` (status dropped; a transition naming the disconnect
        policy): the ``end`` action of ``on_disconnect``. Their code, or None."""
        protocol = self.protocol

        def run() -> str | None:
            with self.manager.sessions.begin() as s:
                st = study_repo.study_trial_of(s, trial_id)
                if st is None:
                    return None
                row = study_repo.participant(s, st.participant_id)
                if row is None or row.status != ParticipantStatus.ACTIVE or row.study != self.study:
                    return None
                if st.position != row.position:  # they have moved on since
                    return None
                now = utcnow()
                view = participant_view(protocol, row)
                study_repo.add_transition(
                    s, row.id, from_position=row.position, to_position=row.position,
                    page=view.page.slug, reason=DISCONNECT_END, at=now,
                )  # fmt: skip
                study_repo.drop_participant(
                    s, row.id, outcome=outcome,
                    outcome_code=outcome_code(protocol, outcome, row.completion_code), at=now,
                )  # fmt: skip
                return row.code

        return await self.manager.writer.run_sync(run)

    async def missed_questions(self, trial_id: int) -> int:
        """The in-game attention questions trial `trial_id` left unanswered."""

        def query(s: Session) -> int:
            return trials_repo.count_game_events(s, trial_id, "presence_missed")

        return await self.manager.read(query)

    async def ended_by_disconnect(self, p: ParticipantView) -> bool:
        """Whether the participation of `p` was ended by a disconnect policy."""

        def query(s: Session) -> bool:
            reason = study_repo.last_transition_reason(s, p.id)
            return reason == DISCONNECT_END

        return await self.manager.read(query)

    # -- trials --------------------------------------------------------------------------------
    async def current_trial(self, p: ParticipantView) -> tuple[StudyTrial, Trial] | None:
        return await self.trials.current(p)

    async def ensure_trial(self, p: ParticipantView) -> Trial:
        return await self.trials.ensure(p)

    @staticmethod
    def trial_closed(trial: Trial) -> bool:
        return trial_closed(trial)

    # -- grounding -----------------------------------------------------------------------------
    async def ground(self, p: ParticipantView, reported: dict[str, float]) -> dict[str, Any]:
        """theta* from the participant's practice (read in a thread, fitted in a process)."""
        probe = self.protocol.trust_probe

        idle = reads_idle_time(self.protocol.trust)

        def query(s: Session) -> tuple[list[Any], dict[str, dict[str, float]] | None, list[Any]]:
            per_trial = practice_probes(s, p.id, probe) if probe.in_practice else None
            games = practice_games(s, p.id) if idle else []
            return practice_logs(s, p.id), per_trial, games

        logs, per_trial, games = await self.manager.read(query)
        result = await self.manager.compute(
            ground_dict, logs, dict(reported), self.protocol.trust, per_trial, games
        )
        return result

    # -- summaries (bots, dashboard) ---------------------------------------------------------------
    async def summary(self, p: ParticipantView) -> dict[str, Any]:
        def query(s: Session) -> list[dict[str, Any]]:
            trials = []
            for st in study_repo.study_trials(s, p.id):
                trial = trials_repo.latest_trial_by_id(s, st.trial_id)
                assert trial is not None
                outcome = trials_repo.outcome_of(s, trial.id)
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
                        "windows": trials_repo.count_rows(s, TrustWindow, trial.id),
                    }
                )
            return trials

        return {
            "code": p.code,
            "status": p.status,
            "outcome": p.outcome,
            "outcome_code": p.outcome_code,
            "condition_order": list(p.assignment.condition_order),
            "position": p.state.position,
            "page": p.page.slug,
            "grounding": p.grounding,
            "trials": await self.manager.read(query),
        }


def ground_dict(
    logs: list[Any],
    reported: dict[str, float],
    settings: Any,
    per_trial: dict[str, dict[str, float]] | None,
    games: list[Any] | None = None,
) -> dict[str, Any]:
    """The grounding fit as JSON (module level: it runs in the worker process); with the
    practice games (`games`: app.study.practice.practice_games) their idle time is read too,
    each stretch cut at the fit's window ends (`settings.window`, kept as the JSON's
    ``idle_window``: the export cuts the practice games' exposures.csv rows there too)."""
    if not games:
        return ground(logs, reported, settings, per_trial=per_trial).to_dict()
    window = float(settings.window)
    logs = with_idle_time(logs, games, window)
    return {
        **ground(logs, reported, settings, per_trial=per_trial).to_dict(),
        "idle_window": window,
    }


__all__ = ["NotAdmitted", "ParticipantView", "StudyService", "UnknownParticipant"]
