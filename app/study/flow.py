"""The participant's way through a study (SPEC §5) as an explicit page sequence with a position.

The server owns the participant's place, as oTree does with `_url_i_should_be_on`: a
participant has an opaque code and an integer position in the page sequence built from the
protocol and their assignment. Every page has exactly one URL, ``/p/{code}/{position}/{slug}``;
a request for any other page of theirs is redirected there, so back, refresh and URL editing
can neither skip nor repeat a phase. A form submitted for a page that is not the current one is
refused, and so is an answer that is out of range or missing: each with a clear message, and
nothing changes.

Everything here is pure: the web layer stores `FlowState` and the answers, and draws the
randomness (participant seed, codes) it passes in.
"""

from __future__ import annotations

import re
import string
import urllib.parse
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from app.constants import ROBOTS, SEED_MAX, SeedStream
from app.data.study_models import ParticipantStatus
from app.study.protocol import Item, Protocol


class PageKind(StrEnum):
    CONSENT = "consent"
    DEMOGRAPHICS = "demographics"
    INSTRUCTIONS = "instructions"
    ATTENTION = "attention"
    PRACTICE = "practice"
    TRUST_SURVEY = "trust_survey"
    CONDITION_INTRO = "condition"
    TRIAL = "trial"
    TRUST_PROBE = "trust_probe"
    FLUENCY = "fluency"
    NASA_TLX = "nasa_tlx"
    PREFERENCE = "preference"
    DEBRIEF = "debrief"


#: Pages that end when a trial ends (the server advances them), not by a form.
TRIAL_PAGES = (PageKind.PRACTICE, PageKind.TRIAL)


@dataclass(frozen=True, slots=True)
class Page:
    kind: PageKind
    condition: str | None = None  # condition id (main phase)
    block: int | None = None  # 0-based position of the condition in the participant's order
    trial: int | None = None  # 1-based trial of the condition
    item: str | None = None  # attention check id

    @property
    def slug(self) -> str:
        parts = [self.kind.value]
        if self.block is not None:
            parts.append(f"b{self.block + 1}")
        if self.trial is not None:
            parts.append(f"t{self.trial}")
        if self.item is not None:
            parts.append(self.item)
        return "-".join(parts)


# -- errors -----------------------------------------------------------------------------------
class FlowError(Exception):
    """The request does not fit where the participant is (wrong page, finished, ...)."""

    status = 409


class AnswerError(FlowError):
    """Answers that are out of range, malformed or missing: `errors` maps field to message."""

    status = 422

    def __init__(self, errors: Mapping[str, str]) -> None:
        self.errors = dict(errors)
        super().__init__("; ".join(f"{k}: {v}" for k, v in self.errors.items()))


# -- assignment: counterbalancing and scenarios ---------------------------------------------
def latin_square(n: int) -> list[tuple[int, ...]]:
    """A balanced Latin square (Williams design) of n conditions: every condition in every
    position equally often, and every ordered pair of neighbours equally often. n rows for even
    n; 2n rows (the square and its mirror) for odd n."""
    if n < 1:
        raise ValueError("need at least one condition")
    # the standard first row 0, 1, n-1, 2, n-2, ...; row r adds r (mod n)
    first = [0] + [((j + 1) // 2) if j % 2 else (n - j // 2) % n for j in range(1, n)]
    rows = [tuple((c + r) % n for c in first) for r in range(n)]
    if n % 2 and n > 1:
        rows += [tuple(reversed(row)) for row in rows]
    return rows


def condition_orders(protocol: Protocol) -> list[tuple[str, ...]]:
    ids = [c.id for c in protocol.main.conditions]
    return [tuple(ids[i] for i in row) for row in latin_square(len(ids))]


def choose_order_row(n_rows: int, completed: Sequence[int], active: Sequence[int]) -> int:
    """The order for a newcomer: the row with the fewest completed plus active participants.

    Counting only participants who completed or are still active means a dropout's row becomes
    the least used again, so it goes to the next newcomer. Ties go to the lowest row.
    """
    if len(completed) != n_rows or len(active) != n_rows:
        raise ValueError("one count per row")
    load = [completed[r] + active[r] for r in range(n_rows)]
    return min(range(n_rows), key=lambda r: (load[r], r))


@dataclass(frozen=True, slots=True)
class Assignment:
    """Everything drawn for one participant, from their seed and counterbalancing row."""

    seed: int
    order_row: int
    condition_order: tuple[str, ...]
    practice_autonomy: dict[str, float]
    practice_seeds: tuple[int, ...]  # one scenario per possible practice trial
    scenario_seeds: tuple[int, ...]  # the main phase's scenarios, the same in every condition
    trial_seeds: dict[str, tuple[int, ...]]  # per condition, the scenarios in play order

    def to_dict(self) -> dict:
        return {
            "seed": self.seed,
            "order_row": self.order_row,
            "condition_order": list(self.condition_order),
            "practice_autonomy": dict(self.practice_autonomy),
            "practice_seeds": list(self.practice_seeds),
            "scenario_seeds": list(self.scenario_seeds),
            "trial_seeds": {k: list(v) for k, v in self.trial_seeds.items()},
        }

    @classmethod
    def from_dict(cls, data: Mapping) -> Assignment:
        return cls(
            seed=int(data["seed"]),
            order_row=int(data["order_row"]),
            condition_order=tuple(data["condition_order"]),
            practice_autonomy={k: float(v) for k, v in data["practice_autonomy"].items()},
            practice_seeds=tuple(int(s) for s in data["practice_seeds"]),
            scenario_seeds=tuple(int(s) for s in data["scenario_seeds"]),
            trial_seeds={k: tuple(int(s) for s in v) for k, v in data["trial_seeds"].items()},
        )


def make_assignment(protocol: Protocol, seed: int, order_row: int) -> Assignment:
    """Draw a participant's practice robots, practice and main scenarios and trial orders."""
    orders = condition_orders(protocol)
    if not 0 <= order_row < len(orders):
        raise ValueError(f"order row {order_row} outside 0..{len(orders) - 1}")
    rng = np.random.default_rng([int(seed), int(SeedStream.ASSIGNMENT)])
    high, low = protocol.practice.autonomies
    swap = protocol.practice.randomise_robots and bool(rng.integers(2))
    practice_autonomy = {"R1": low, "R2": high} if swap else {"R1": high, "R2": low}
    n_main = protocol.main.trials_per_condition
    n_practice = protocol.practice.max_trials
    if protocol.main.scenario_seeds is not None:
        main_seeds = tuple(int(s) for s in protocol.main.scenario_seeds)
        practice = rng.choice(SEED_MAX, size=n_practice + n_main, replace=False)
        practice_seeds = tuple(int(s) for s in practice if int(s) not in main_seeds)[:n_practice]
    else:
        drawn = rng.choice(SEED_MAX, size=n_practice + n_main, replace=False)
        practice_seeds = tuple(int(s) for s in drawn[:n_practice])
        main_seeds = tuple(int(s) for s in drawn[n_practice:])
    trial_seeds = {
        c.id: tuple(main_seeds[i] for i in rng.permutation(n_main))
        for c in protocol.main.conditions
    }
    return Assignment(
        seed=int(seed),
        order_row=order_row,
        condition_order=orders[order_row],
        practice_autonomy=practice_autonomy,
        practice_seeds=practice_seeds,
        scenario_seeds=main_seeds,
        trial_seeds=trial_seeds,
    )


# -- the page sequence -------------------------------------------------------------------------
def build_pages(protocol: Protocol, condition_order: Sequence[str]) -> list[Page]:
    """The participant's whole page sequence, in order."""
    checks = protocol.attention_checks
    attention = {"instructions": [], "practice": [], "condition": []}
    if checks.enabled:
        for check in checks.items:
            attention[check.after].append(Page(PageKind.ATTENTION, item=check.id))
    pages = [Page(PageKind.CONSENT)]
    if protocol.demographics.enabled:
        pages.append(Page(PageKind.DEMOGRAPHICS))
    pages.append(Page(PageKind.INSTRUCTIONS))
    pages += attention["instructions"]
    pages.append(Page(PageKind.PRACTICE))
    pages.append(Page(PageKind.TRUST_SURVEY))
    pages += attention["practice"]
    for block, cid in enumerate(condition_order):
        protocol.condition(cid)  # KeyError for an unknown condition
        pages.append(Page(PageKind.CONDITION_INTRO, condition=cid, block=block))
        for trial in range(1, protocol.main.trials_per_condition + 1):
            pages.append(Page(PageKind.TRIAL, condition=cid, block=block, trial=trial))
            if protocol.trust_probe.enabled:
                pages.append(Page(PageKind.TRUST_PROBE, condition=cid, block=block, trial=trial))
        pages.append(Page(PageKind.FLUENCY, condition=cid, block=block))
        if protocol.nasa_tlx.enabled:
            pages.append(Page(PageKind.NASA_TLX, condition=cid, block=block))
        pages += [replace(p, condition=cid, block=block) for p in attention["condition"]]
    pages.append(Page(PageKind.PREFERENCE))
    pages.append(Page(PageKind.DEBRIEF))
    return pages


def page_url(code: str, position: int, page: Page) -> str:
    return f"/p/{code}/{position}/{page.slug}"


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

    def __init__(self, protocol: Protocol, condition_order: Sequence[str]) -> None:
        self.protocol = protocol
        self.condition_order = tuple(condition_order)
        self.pages = build_pages(protocol, self.condition_order)
        self.debrief = len(self.pages) - 1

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
            raise FlowError("no trial is played on this page")
        seed = assignment.trial_seeds[page.condition][page.trial - 1]
        return TrialSlot("main", page.trial, page.condition, seed, page.block)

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
                f"that page is not the current one (you are on page {state.position + 1}: "
                f"{self.page(state).kind.value}); nothing was saved"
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

    def trial_finished(self, state: FlowState, position: int) -> FlowState:
        """The trial of the current page ended (called by the server, never by a form)."""
        page = self._check_current(state, position)
        if page.kind is PageKind.TRIAL:
            return self._advance(state)
        if page.kind is PageKind.PRACTICE and self.practice_playing(state):
            done = state.practice_done + 1
            state = replace(state, practice_done=done)
            if done >= self.protocol.practice.max_trials and not self.practice_probe_pending(state):
                return self._advance(state)
            return state
        raise FlowError("no trial is being played on this page")

    def submit(self, state: FlowState, position: int, form: Mapping[str, str]) -> Submission:
        """A form for page `position`: validate it and move on, or raise FlowError/AnswerError."""
        sub = self._submit(state, position, form)
        return replace(sub, status=self.status(sub.state))

    def _submit(self, state: FlowState, position: int, form: Mapping[str, str]) -> Submission:
        page = self._check_current(state, position)
        kind = page.kind
        p = self.protocol
        if kind is PageKind.DEBRIEF:
            raise FlowError("the study is complete; there is nothing more to submit")
        if kind is PageKind.TRIAL:
            raise FlowError("this page moves on by itself when the trial ends")
        if kind is PageKind.PRACTICE:
            return self._practice_choice(state, form)
        if kind is PageKind.CONSENT:
            if form.get("agree") != "yes":
                raise AnswerError({"agree": "you must agree to take part to continue"})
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
            s = p.trust_probe
            return Submission(self._advance(state), validate_robot_ratings(form, s.min, s.max))
        if kind is PageKind.FLUENCY:
            return Submission(self._advance(state), validate_ratings(p.surveys.fluency, form))
        if kind is PageKind.NASA_TLX:
            return Submission(self._advance(state), validate_ratings(p.nasa_tlx.items, form))
        if kind is PageKind.PREFERENCE:
            labels = {p.condition(c).label: c for c in self.condition_order}
            choice = form.get("preference", "")
            if choice not in labels:
                raise AnswerError({"preference": f"choose one of {', '.join(labels)}"})
            return Submission(self._advance(state), {"preference": labels[choice]})
        if kind is PageKind.ATTENTION:
            return self._attention(state, page, form)
        raise FlowError(f"unknown page {kind}")  # pragma: no cover

    def _practice_choice(self, state: FlowState, form: Mapping[str, str]) -> Submission:
        if self.practice_playing(state):
            raise FlowError("finish the practice trial first")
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
                raise AnswerError({"choice": f"at most {hi} practice trials"})
            return Submission(
                replace(state, practice_started=state.practice_done + 1), advanced=False
            )
        if choice == "done":
            if state.practice_done < lo:
                raise AnswerError({"choice": f"play at least {lo} practice trials"})
            return Submission(self._advance(state), {"practice_trials": state.practice_done})
        raise AnswerError({"choice": "choose 'another' trial or 'done'"})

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


# -- answers -------------------------------------------------------------------------------
_INT = re.compile(r"[+-]?\d{1,6}")  # whole value: fullmatch (a "$" would allow "7\n")


def _integer(raw: str | None, low: int, high: int) -> tuple[int | None, str | None]:
    if raw is None or str(raw).strip() == "":
        return None, "required"
    text = str(raw).strip()
    if not _INT.fullmatch(text):
        return None, f"must be a whole number from {low} to {high}"
    value = int(text)
    if not low <= value <= high:
        return None, f"{value} is outside {low}-{high}"
    return value, None


def validate_ratings(items: Sequence[Item], form: Mapping[str, str]) -> dict[str, int | str]:
    """Every item answered with an integer in its range (or omitted when not required)."""
    answers: dict[str, int | str] = {}
    errors: dict[str, str] = {}
    for item in items:
        raw = form.get(item.id)
        if (raw is None or str(raw).strip() == "") and not item.required:
            continue
        value, error = _integer(raw, item.min, item.max)
        if error:
            errors[item.id] = error
        else:
            answers[item.id] = value  # type: ignore[assignment]
    if errors:
        raise AnswerError(errors)
    return answers


def validate_robot_ratings(
    form: Mapping[str, str], low: int, high: int, robots: Sequence[str] = ROBOTS
) -> dict[str, int | str]:
    return validate_ratings([Item(id=r.lower(), text=r, min=low, max=high) for r in robots], form)


def validate_demographics(protocol: Protocol, form: Mapping[str, str]) -> dict[str, int | str]:
    demo = protocol.demographics
    answers: dict[str, int | str] = {}
    errors: dict[str, str] = {}
    if demo.age:
        value, error = _integer(form.get("age"), 18, 120)
        if error:
            errors["age"] = error
        else:
            answers["age"] = value  # type: ignore[assignment]
    for item in demo.choices:
        raw = form.get(item.id, "")
        if raw == "" and not item.required:
            continue
        if raw not in item.choices:
            errors[item.id] = "required" if raw == "" else "not one of the choices"
        else:
            answers[item.id] = raw
    if errors:
        raise AnswerError(errors)
    return answers


# -- crowdsourcing -----------------------------------------------------------------------------
ENTRY_PARAMS = ("PROLIFIC_PID", "STUDY_ID", "SESSION_ID")
_PARAM = re.compile(r"[A-Za-z0-9_.\-]{1,64}")  # whole value: fullmatch


def entry_params(query: Mapping[str, str] | Iterable[tuple[str, str]]) -> dict[str, str]:
    """The crowdsourcing parameters of an entry link (others are ignored).

    Each may be absent; one that is present must be a single non-empty id of 1-64 letters,
    digits, '.', '_' or '-'. An empty value (``PROLIFIC_PID=``, a recruitment site that did not
    fill in its placeholder), a repeated one or a malformed one is refused: `AnswerError`
    naming each.
    """
    pairs = list(query.items()) if isinstance(query, Mapping) else list(query)
    out: dict[str, str] = {}
    errors: dict[str, str] = {}
    for name in ENTRY_PARAMS:
        values = [value for key, value in pairs if key == name]
        if not values:
            continue
        if len(values) > 1:
            errors[name] = "is given more than once"
        elif values[0] == "":
            errors[name] = "is empty"
        elif not _PARAM.fullmatch(values[0]):
            errors[name] = "must be 1-64 letters, digits, '.', '_' or '-'"
        else:
            out[name] = values[0]
    if errors:
        raise AnswerError(errors)
    return out


_CODE_ALPHABET = string.ascii_uppercase + string.digits


def completion_code(protocol: Protocol, random_bytes: bytes) -> str:
    """The protocol's fixed code, or one made from `random_bytes` (8 characters)."""
    if protocol.completion.code:
        return protocol.completion.code
    if len(random_bytes) < 8:
        raise ValueError("need 8 random bytes")
    return "".join(_CODE_ALPHABET[b % len(_CODE_ALPHABET)] for b in random_bytes[:8])


def completion_url(protocol: Protocol, code: str, params: Mapping[str, str]) -> str | None:
    template = protocol.completion.redirect_url
    if template is None:
        return None
    values = {"code": urllib.parse.quote(code, safe="")}
    for name in ENTRY_PARAMS:
        values[name] = urllib.parse.quote(params.get(name, ""), safe="")
    return string.Formatter().vformat(template, (), _Missing(values))


class _Missing(dict):
    def __missing__(self, key: str) -> str:
        return ""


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
    "choose_order_row",
    "completion_code",
    "completion_url",
    "condition_orders",
    "entry_params",
    "latin_square",
    "make_assignment",
    "page_url",
    "validate_demographics",
    "validate_ratings",
    "validate_robot_ratings",
]
