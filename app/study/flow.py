"""The participant's way through a study (SPEC §5) as an explicit page sequence with a position.

The server owns the participant's place, as oTree does with `_url_i_should_be_on`: a
participant has an opaque code and an integer position in the page sequence built from the
protocol and their assignment. Every page has exactly one URL, ``/p/{code}/{position}/{slug}``;
a request for any other page of theirs is redirected there, so back, refresh and URL editing
can neither skip nor repeat a phase. A form submitted for a page that is not the current one is
refused, and so is an answer that is out of range or missing: each with a clear message, and
nothing changes.

Everything here is pure: the web layer stores `FlowState` and the answers, and draws the
randomness (participant seed, codes) it passes in. The parts live in their own modules and are
re-exported here: the pages (:mod:`app.study.pages`), counterbalancing and scenarios
(:mod:`app.study.assignment`), answer checks (:mod:`app.study.answers`), the crowdsourcing
link and completion code (:mod:`app.study.crowdsourcing`) and the errors
(:mod:`app.study.flow_errors`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

from app.constants import ROBOTS
from app.data.study_models import ParticipantStatus
from app.i18n import N_, Message
from app.study.answers import validate_demographics, validate_ratings, validate_robot_ratings
from app.study.assignment import (
    Assignment,
    choose_label_row,
    choose_order_row,
    condition_orders,
    latin_square,
    make_assignment,
    team_labels,
)
from app.study.crowdsourcing import ENTRY_PARAMS, completion_code, completion_url, entry_params
from app.study.flow_errors import AnswerError, FlowError
from app.study.pages import TRIAL_PAGES, Page, PageKind, build_pages, page_url
from app.study.protocol import Item, Protocol


@dataclass(frozen=True, slots=True)
class FlowState:
    """Where a participant is: `position` in the page sequence and the practice counters."""

    position: int = 0
    practice_started: int = 0
    practice_done: int = 0
    practice_probed: int = 0  # practice trials whose trust probe is answered
    attention_failures: int = 0
    excluded: bool = False


@dataclass(frozen=True, slots=True)
class Submission:
    """The result of a valid form: the new state and the answers to store (item -> value).

    ``status`` is the participant's status once this submission is stored (None: still active);
    ``reported_trust`` the trust in each robot on [0, 1], from the post-practice trust survey.
    """

    state: FlowState
    answers: dict[str, int | str] = field(default_factory=dict)
    advanced: bool = True
    trial: int | None = None  # the practice trial the answers are about (practice probe)
    status: ParticipantStatus | None = None
    reported_trust: dict[str, float] | None = None


@dataclass(frozen=True, slots=True)
class TrialSlot:
    """The trial a trial page (or the practice page) plays: its phase, 1-based index within the
    phase (practice) or condition (main), the condition and the scenario seed."""

    phase: str  # "practice" | "main"
    index: int
    condition: str | None
    seed: int
    block: int | None = None


def scaled(value: float, low: float, high: float) -> float:
    """An answer on the scale ``low``..``high`` mapped to [0, 1] (trust G of SPEC §3)."""
    return (float(value) - low) / (high - low)


class Flow:
    """A participant's page sequence and the rules to move along it."""

    def __init__(
        self,
        protocol: Protocol,
        condition_order: Sequence[str],
        labels: Mapping[str, str] | None = None,
    ) -> None:
        self.protocol = protocol
        self.condition_order = tuple(condition_order)
        self.pages = build_pages(protocol, self.condition_order)
        self.debrief = len(self.pages) - 1
        #: the team name of each condition as this participant sees it (default: its label)
        self.labels = {c.id: c.label for c in protocol.main.conditions} | dict(labels or {})

    def label(self, condition_id: str) -> str:
        """The team name the participant sees for condition `condition_id`."""
        return self.labels[condition_id]

    def page(self, state: FlowState) -> Page:
        return self.pages[state.position]

    def url(self, code: str, state: FlowState) -> str:
        """The URL the participant should be on."""
        return page_url(code, state.position, self.page(state))

    def is_current(self, state: FlowState, position: int, slug: str | None = None) -> bool:
        if position != state.position:
            return False
        return slug is None or slug == self.page(state).slug

    @property
    def start(self) -> FlowState:
        return FlowState()

    def status(self, state: FlowState) -> ParticipantStatus | None:
        """The participant's status at ``state``: completed or excluded on reaching the debrief
        (excluded when an attention-check rule cut the study short), else None (active)."""
        if state.position != self.debrief:
            return None
        cut_short = state.excluded and self.protocol.attention_checks.on_exclusion == "end"
        return ParticipantStatus.EXCLUDED if cut_short else ParticipantStatus.COMPLETED

    def trial_slot(self, state: FlowState, assignment: Assignment) -> TrialSlot:
        """The trial the current page plays (a trial page, or the practice page playing)."""
        page = self.page(state)
        if page.kind is PageKind.PRACTICE and state.practice_started >= 1:
            index = state.practice_started
            return TrialSlot("practice", index, None, assignment.practice_seeds[index - 1])
        if page.kind is not PageKind.TRIAL or page.condition is None or not page.trial:
            raise FlowError(N_("no trial is played on this page"))
        seed = assignment.trial_seeds[page.condition][page.trial - 1]
        return TrialSlot("main", page.trial, page.condition, seed, page.block)

    def outcome(self, state: FlowState) -> str | None:
        """How the participation ends at ``state``: ``completed`` or ``failed_attention`` on
        reaching the debrief (the attention rule cut it short), else None (it goes on)."""
        status = self.status(state)
        if status is None:
            return None
        return "failed_attention" if status is ParticipantStatus.EXCLUDED else "completed"

    # -- moving on ---------------------------------------------------------------------------
    def _advance(self, state: FlowState) -> FlowState:
        position = min(state.position + 1, self.debrief)
        state = replace(state, position=position)
        if self.pages[position].kind is PageKind.PRACTICE:
            state = replace(state, practice_started=1, practice_done=0, practice_probed=0)
        return state

    def _check_current(self, state: FlowState, position: int) -> Page:
        if position != state.position:
            raise FlowError(
                Message(
                    "that page is not the current one (you are on page {n}: {kind}); nothing "
                    "was saved",
                    n=state.position + 1,
                    kind=self.page(state).kind.value,
                )
            )
        return self.page(state)

    def practice_playing(self, state: FlowState) -> bool:
        """On the practice page: is a practice trial to be played (rather than the choice)?"""
        return (
            self.page(state).kind is PageKind.PRACTICE
            and state.practice_started > state.practice_done
        )

    def practice_probe_pending(self, state: FlowState) -> bool:
        """On the practice page: is the trust probe of the last practice trial to be answered?"""
        return (
            self.page(state).kind is PageKind.PRACTICE
            and self.protocol.trust_probe.in_practice
            and state.practice_done > state.practice_probed
        )

    def trial_finished(self, state: FlowState, position: int, missed: int = 0) -> FlowState:
        """The trial of the current page ended (called by the server, never by a form);
        `missed`: the in-game attention questions it left unanswered, which count as failed
        attention checks when ``attention_checks.in_game.counts`` (an exclusion that ends the
        study goes to the debrief)."""
        page = self._check_current(state, position)
        checks = self.protocol.attention_checks
        if missed and checks.in_game.counts:
            failures = state.attention_failures + missed
            excluded = state.excluded or failures > checks.max_failures
            state = replace(state, attention_failures=failures, excluded=excluded)
            if excluded and checks.on_exclusion == "end":
                if page.kind is PageKind.PRACTICE and self.practice_playing(state):
                    state = replace(state, practice_done=state.practice_done + 1)
                return replace(state, position=self.debrief)
        if page.kind is PageKind.TRIAL:
            return self._advance(state)
        if page.kind is PageKind.PRACTICE and self.practice_playing(state):
            done = state.practice_done + 1
            state = replace(state, practice_done=done)
            if done >= self.protocol.practice.max_trials and not self.practice_probe_pending(state):
                return self._advance(state)
            return state
        raise FlowError(N_("no trial is being played on this page"))

    def submit(self, state: FlowState, position: int, form: Mapping[str, str]) -> Submission:
        """A form for page `position`: validate it and move on, or raise FlowError/AnswerError."""
        sub = self._submit(state, position, form)
        return replace(sub, status=self.status(sub.state))

    def _submit(self, state: FlowState, position: int, form: Mapping[str, str]) -> Submission:
        page = self._check_current(state, position)
        kind = page.kind
        p = self.protocol
        if kind is PageKind.DEBRIEF:
            raise FlowError(N_("the study is complete; there is nothing more to submit"))
        if kind is PageKind.TRIAL:
            raise FlowError(N_("this page moves on by itself when the trial ends"))
        if kind is PageKind.PRACTICE:
            return self._practice_choice(state, form)
        if kind is PageKind.CONSENT:
            if form.get("agree") != "yes":
                raise AnswerError({"agree": N_("you must agree to take part to continue")})
            return Submission(self._advance(state), {"consent": "yes"})
        if kind in (PageKind.INSTRUCTIONS, PageKind.CONDITION_INTRO):
            return Submission(self._advance(state))
        if kind is PageKind.DEMOGRAPHICS:
            return Submission(self._advance(state), validate_demographics(p, form))
        if kind is PageKind.TRUST_SURVEY:
            s = p.surveys.trust
            answers = validate_robot_ratings(form, s.min, s.max)
            reported = {r: scaled(int(answers[r.lower()]), s.min, s.max) for r in ROBOTS}
            return Submission(self._advance(state), answers, reported_trust=reported)
        if kind is PageKind.TRUST_PROBE:
            probe = p.trust_probe
            answers = validate_robot_ratings(form, probe.min, probe.max)
            return Submission(self._advance(state), answers)
        if kind is PageKind.FLUENCY:
            return Submission(self._advance(state), validate_ratings(p.surveys.fluency, form))
        if kind is PageKind.NASA_TLX:
            return Submission(self._advance(state), validate_ratings(p.nasa_tlx.items, form))
        if kind is PageKind.PREFERENCE:
            labels = {self.label(c): c for c in self.condition_order}
            choice = form.get("preference", "")
            if choice not in labels:
                raise AnswerError(
                    {"preference": Message("choose one of {labels}", labels=", ".join(labels))}
                )
            return Submission(self._advance(state), {"preference": labels[choice]})
        if kind is PageKind.ATTENTION:
            return self._attention(state, page, form)
        raise FlowError(f"unknown page {kind}")  # pragma: no cover

    def _practice_choice(self, state: FlowState, form: Mapping[str, str]) -> Submission:
        if self.practice_playing(state):
            raise FlowError(N_("finish the practice trial first"))
        if self.practice_probe_pending(state):
            s = self.protocol.trust_probe
            answers = validate_robot_ratings(form, s.min, s.max)
            done = state.practice_done
            state = replace(state, practice_probed=done)
            if done >= self.protocol.practice.max_trials:
                return Submission(self._advance(state), answers, trial=done)
            return Submission(state, answers, advanced=False, trial=done)
        choice = form.get("choice", "")
        lo, hi = self.protocol.practice.min_trials, self.protocol.practice.max_trials
        if choice == "another":
            if state.practice_done >= hi:
                raise AnswerError({"choice": Message("at most {n} practice trials", n=hi)})
            return Submission(
                replace(state, practice_started=state.practice_done + 1), advanced=False
            )
        if choice == "done":
            if state.practice_done < lo:
                raise AnswerError({"choice": Message("play at least {n} practice trials", n=lo)})
            return Submission(self._advance(state), {"practice_trials": state.practice_done})
        raise AnswerError({"choice": N_("choose 'another' trial or 'done'")})

    def _attention(self, state: FlowState, page: Page, form: Mapping[str, str]) -> Submission:
        checks = self.protocol.attention_checks
        check = next(c for c in checks.items if c.id == page.item)
        answer = validate_ratings((Item(id=check.id, text=check.text),), form)
        failures = state.attention_failures + (answer[check.id] != check.expected)
        excluded = failures > checks.max_failures
        state = replace(state, attention_failures=failures, excluded=excluded)
        if excluded and checks.on_exclusion == "end":
            return Submission(replace(state, position=self.debrief), answer)
        return Submission(self._advance(state), answer)


__all__ = [
    "ENTRY_PARAMS",
    "TRIAL_PAGES",
    "AnswerError",
    "Assignment",
    "Flow",
    "FlowError",
    "FlowState",
    "Page",
    "PageKind",
    "Submission",
    "build_pages",
    "choose_label_row",
    "choose_order_row",
    "completion_code",
    "completion_url",
    "condition_orders",
    "entry_params",
    "latin_square",
    "make_assignment",
    "page_url",
    "team_labels",
    "validate_demographics",
    "validate_ratings",
    "validate_robot_ratings",
]
