"""The participant flow: page order, the URL rule, answers, counterbalancing, scenarios."""

import itertools
from collections import Counter

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.study.flow import (
    AnswerError,
    Flow,
    FlowError,
    PageKind,
    choose_order_row,
    completion_code,
    completion_url,
    condition_orders,
    entry_params,
    latin_square,
    make_assignment,
)
from app.study.protocol import Protocol, parse_protocol

P = Protocol()
FLUENCY = {"easy": "7", "helpful": "8", "trust": "6", "member": "5", "improve": "9"}


def kinds(flow):
    return [p.kind for p in flow.pages]


def test_the_default_page_sequence_is_the_papers_procedure():
    flow = Flow(P, ("baseline", "trust_preserved"))
    k = kinds(flow)
    assert k[:4] == [
        PageKind.CONSENT,
        PageKind.INSTRUCTIONS,
        PageKind.PRACTICE,
        PageKind.TRUST_SURVEY,
    ]
    main = k[4:-2]
    block = [PageKind.CONDITION_INTRO] + [PageKind.TRIAL] * 6 + [PageKind.FLUENCY]
    assert main == block * 2
    assert k[-2:] == [PageKind.PREFERENCE, PageKind.DEBRIEF]
    assert [p.condition for p in flow.pages if p.kind is PageKind.TRIAL] == ["baseline"] * 6 + [
        "trust_preserved"
    ] * 6
    slugs = [p.slug for p in flow.pages]
    assert len(set(slugs)) == len(slugs)


def test_optional_blocks_add_their_pages():
    p = parse_protocol(
        "demographics: {enabled: true}\ntrust_probe: {enabled: true}\nnasa_tlx: {enabled: true}\n"
        "attention_checks: {enabled: true}\nmain: {trials_per_condition: 2}\n"
    )
    k = kinds(Flow(p, ("trust_preserved", "baseline")))
    assert k[1] is PageKind.DEMOGRAPHICS
    assert k.count(PageKind.TRUST_PROBE) == 4
    assert k.count(PageKind.NASA_TLX) == 2
    assert k.count(PageKind.ATTENTION) == 2
    i = k.index(PageKind.TRIAL)
    assert k[i : i + 4] == [PageKind.TRIAL, PageKind.TRUST_PROBE] * 2


def walk_to(flow, kind, state=None):
    state = state or flow.start
    forms = {
        PageKind.CONSENT: {"agree": "yes"},
        PageKind.TRUST_SURVEY: {"r1": "8", "r2": "3"},
        PageKind.FLUENCY: FLUENCY,
        PageKind.PREFERENCE: {"preference": "Team B"},
    }
    while flow.page(state).kind is not kind:
        page = flow.page(state)
        if page.kind in (PageKind.PRACTICE, PageKind.TRIAL):
            if page.kind is PageKind.PRACTICE and not flow.practice_playing(state):
                state = flow.submit(state, state.position, {"choice": "done"}).state
            else:
                state = flow.trial_finished(state, state.position)
        else:
            state = flow.submit(state, state.position, forms.get(page.kind, {})).state
    return state


def test_a_whole_walk_reaches_the_debrief_and_stops_there():
    flow = Flow(P, ("baseline", "trust_preserved"))
    state = walk_to(flow, PageKind.DEBRIEF)
    assert state.position == flow.debrief
    with pytest.raises(FlowError, match="complete"):
        flow.submit(state, state.position, {})


def test_the_url_rule_names_one_url_per_position():
    flow = Flow(P, ("baseline", "trust_preserved"))
    state = walk_to(flow, PageKind.TRUST_SURVEY)
    assert flow.url("abc", state) == f"/p/abc/{state.position}/trust_survey"
    assert flow.is_current(state, state.position, "trust_survey")
    assert not flow.is_current(state, state.position - 1)
    assert not flow.is_current(state, state.position, "practice")


def test_a_form_for_another_page_is_refused_and_changes_nothing():
    flow = Flow(P, ("baseline", "trust_preserved"))
    state = walk_to(flow, PageKind.TRUST_SURVEY)
    for position in (0, 1, state.position + 1, state.position + 5):
        with pytest.raises(FlowError, match="not the current one"):
            flow.submit(state, position, {"agree": "yes"})
    with pytest.raises(FlowError):
        flow.trial_finished(state, state.position)  # no trial on a survey page


@pytest.mark.parametrize(
    ("form", "field", "words"),
    [
        ({"r1": "11", "r2": "3"}, "r1", "outside 0-10"),
        ({"r1": "-1", "r2": "3"}, "r1", "outside"),
        ({"r1": "5"}, "r2", "required"),
        ({"r1": "5.5", "r2": "3"}, "r1", "whole number"),
        ({"r1": "five", "r2": "3"}, "r1", "whole number"),
        ({"r1": "", "r2": "3"}, "r1", "required"),
    ],
)
def test_bad_trust_answers_are_refused(form, field, words):
    flow = Flow(P, ("baseline", "trust_preserved"))
    state = walk_to(flow, PageKind.TRUST_SURVEY)
    with pytest.raises(AnswerError) as info:
        flow.submit(state, state.position, form)
    assert words in info.value.errors[field]
    assert info.value.status == 422


def test_fluency_requires_every_item():
    flow = Flow(P, ("baseline", "trust_preserved"))
    state = walk_to(flow, PageKind.FLUENCY)
    for item in FLUENCY:
        form = {k: v for k, v in FLUENCY.items() if k != item}
        with pytest.raises(AnswerError) as info:
            flow.submit(state, state.position, form)
        assert set(info.value.errors) == {item}
    sub = flow.submit(state, state.position, FLUENCY)
    assert sub.answers == {k: int(v) for k, v in FLUENCY.items()}


def test_consent_must_be_given():
    flow = Flow(P, ("baseline", "trust_preserved"))
    with pytest.raises(AnswerError, match="agree"):
        flow.submit(flow.start, 0, {"agree": "no"})


def test_practice_runs_one_to_five_trials_at_the_participants_choice():
    flow = Flow(P, ("baseline", "trust_preserved"))
    state = walk_to(flow, PageKind.PRACTICE)
    assert flow.practice_playing(state)
    with pytest.raises(FlowError, match="finish the practice trial"):
        flow.submit(state, state.position, {"choice": "done"})
    for n in range(1, 5):
        state = flow.trial_finished(state, state.position)
        assert flow.page(state).kind is PageKind.PRACTICE and not flow.practice_playing(state)
        with pytest.raises(FlowError):
            flow.trial_finished(state, state.position)  # no trial running between trials
        state = flow.submit(state, state.position, {"choice": "another"}).state
        assert state.practice_started == n + 1
    state = flow.trial_finished(state, state.position)  # the fifth: moves on by itself
    assert flow.page(state).kind is PageKind.TRUST_SURVEY
    assert state.practice_done == 5


def test_practice_can_stop_after_the_minimum():
    p = parse_protocol("practice: {min_trials: 2, max_trials: 3}\n")
    flow = Flow(p, ("baseline", "trust_preserved"))
    state = flow.trial_finished(walk_to(flow, PageKind.PRACTICE), 2)
    with pytest.raises(AnswerError, match="at least 2"):
        flow.submit(state, state.position, {"choice": "done"})
    with pytest.raises(AnswerError):
        flow.submit(state, state.position, {"choice": "whatever"})


def test_preference_takes_a_team_label_and_stores_the_condition():
    flow = Flow(P, ("trust_preserved", "baseline"))
    state = walk_to(flow, PageKind.PREFERENCE)
    with pytest.raises(AnswerError):
        flow.submit(state, state.position, {"preference": "trust_preserved"})
    assert flow.submit(state, state.position, {"preference": "Team B"}).answers == {
        "preference": "trust_preserved"
    }


def test_attention_checks_exclude_per_the_rule():
    p = parse_protocol(
        "attention_checks: {enabled: true, on_exclusion: end}\nmain: {trials_per_condition: 1}\n"
    )
    flow = Flow(p, ("baseline", "trust_preserved"))
    state = walk_to(flow, PageKind.ATTENTION)
    sub = flow.submit(state, state.position, {"attention_1": "7"})
    assert not sub.state.excluded
    state = walk_to(flow, PageKind.ATTENTION, sub.state)
    sub = flow.submit(state, state.position, {"attention_1": "3"})
    assert sub.state.excluded and sub.state.position == flow.debrief


# -- counterbalancing --------------------------------------------------------------------------
@pytest.mark.parametrize("n", range(2, 8))
def test_the_latin_square_is_balanced(n):
    rows = latin_square(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    for position in range(n):
        assert Counter(row[position] for row in rows) == Counter(
            {c: len(rows) // n for c in range(n)}
        )
    pairs = Counter((row[i], row[i + 1]) for row in rows for i in range(n - 1))
    assert set(pairs.values()) == ({1} if n % 2 == 0 else {2})
    assert len(pairs) == n * (n - 1)


def test_sixteen_newcomers_split_eight_eight():
    rows = len(condition_orders(P))
    completed, active = [0] * rows, [0] * rows
    for _ in range(16):
        active[choose_order_row(rows, completed, active)] += 1
    assert active == [8, 8]


def test_a_dropouts_order_goes_to_the_next_newcomer():
    completed, active = [3, 3], [0, 0]
    row = choose_order_row(2, completed, active)
    active[row] += 1
    other = choose_order_row(2, completed, active)
    assert other != row
    active[other] += 1
    active[row] -= 1  # the first newcomer drops out
    assert choose_order_row(2, completed, active) == row


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**40), st.integers(0, 1))
def test_assignment_same_scenarios_in_both_conditions_in_independent_orders(seed, row):
    a = make_assignment(P, seed, row)
    assert a == make_assignment(P, seed, row)
    assert a.condition_order == condition_orders(P)[row]
    assert len(a.scenario_seeds) == 6 == len(set(a.scenario_seeds))
    for order in a.trial_seeds.values():
        assert sorted(order) == sorted(a.scenario_seeds)
    assert len(a.practice_seeds) == 5
    assert not set(a.practice_seeds) & set(a.scenario_seeds)
    assert sorted(a.practice_autonomy.values()) == [0.1, 0.9]
    assert type(a).from_dict(a.to_dict()) == a


def test_orders_and_practice_robots_vary_over_participants():
    assignments = [make_assignment(P, seed, 0) for seed in range(200)]
    assert 60 < sum(a.practice_autonomy["R1"] == 0.9 for a in assignments) < 140
    same = sum(a.trial_seeds["baseline"] == a.trial_seeds["trust_preserved"] for a in assignments)
    assert same < 5  # independently shuffled (1/720 chance each)
    fixed = parse_protocol("main: {trials_per_condition: 2, scenario_seeds: [11, 12]}\n")
    a = make_assignment(fixed, 7, 1)
    assert a.scenario_seeds == (11, 12) and 11 not in a.practice_seeds


def test_practice_robots_can_be_fixed():
    p = parse_protocol("practice: {randomise_robots: false}\n")
    assert all(
        make_assignment(p, s, 0).practice_autonomy == {"R1": 0.9, "R2": 0.1} for s in range(20)
    )


# -- crowdsourcing -----------------------------------------------------------------------------
def test_entry_parameters_are_kept_and_checked():
    q = {"PROLIFIC_PID": "5f1a2b", "STUDY_ID": "s1", "SESSION_ID": "x-9", "other": "<b>"}
    assert entry_params(q) == {"PROLIFIC_PID": "5f1a2b", "STUDY_ID": "s1", "SESSION_ID": "x-9"}
    with pytest.raises(AnswerError, match="PROLIFIC_PID"):
        entry_params({"PROLIFIC_PID": "<script>"})
    with pytest.raises(AnswerError):
        entry_params({"STUDY_ID": "x" * 65})


def test_completion_code_and_redirect():
    code = completion_code(P, bytes(range(8)))
    assert len(code) == 8 and code.isalnum()
    fixed = parse_protocol(
        "completion: {code: C0DE, redirect_url: 'https://app.prolific.com/submissions/complete?cc={code}&p={PROLIFIC_PID}'}\n"
    )
    assert completion_code(fixed, b"") == "C0DE"
    assert completion_url(fixed, "C0DE", {"PROLIFIC_PID": "a b"}) == (
        "https://app.prolific.com/submissions/complete?cc=C0DE&p=a%20b"
    )
    assert completion_url(P, code, {}) is None


def test_every_condition_order_gives_a_valid_flow():
    for order in itertools.permutations([c.id for c in P.main.conditions]):
        assert walk_to(Flow(P, order), PageKind.DEBRIEF).position == len(Flow(P, order).pages) - 1


def test_three_conditions_with_their_own_settings_are_counterbalanced_by_a_latin_square():
    p = parse_protocol(
        """
main:
  trials_per_condition: 2
  conditions:
    - {id: baseline, strategy: baseline, label: Team A}
    - {id: tp, strategy: trust_preserved, label: Team B}
    - id: tp_norepair
      strategy: trust_preserved
      label: Team C
      autonomy: {repair: {explanation: false, seek_confirmation: false, convey_uncertainty: false,
                          show_critical_states: false, apology: false}}
"""
    )
    orders = condition_orders(p)
    assert len(orders) == 6 and len(set(orders)) == 6
    assert p.autonomy_for("tp_norepair").repair.enabled() == frozenset()
    assert p.autonomy_for("tp") == p.autonomy
    rows, completed, active = len(orders), [0] * 6, [0] * 6
    for _ in range(12):
        active[choose_order_row(rows, completed, active)] += 1
    assert active == [2] * 6
    flow = Flow(p, orders[3])
    assert [pg.condition for pg in flow.pages if pg.kind is PageKind.FLUENCY] == list(orders[3])
    assert walk_to(flow, PageKind.PREFERENCE).position == len(flow.pages) - 2


def test_the_practice_trust_probe_follows_every_practice_trial():
    p = parse_protocol(
        "trust_probe: {enabled: true, in_practice: true}\npractice: {min_trials: 1, max_trials: 2}\n"
    )
    flow = Flow(p, ("baseline", "trust_preserved"))
    state = flow.trial_finished(walk_to(flow, PageKind.PRACTICE), 2)
    assert flow.practice_probe_pending(state)
    with pytest.raises(AnswerError):
        flow.submit(state, 2, {"choice": "done"})  # the probe first
    sub = flow.submit(state, 2, {"r1": "9", "r2": "2"})
    assert sub.trial == 1 and sub.answers == {"r1": 9, "r2": 2} and not sub.advanced
    state = flow.submit(sub.state, 2, {"choice": "another"}).state
    state = flow.trial_finished(state, 2)  # the last practice trial: its probe, then on
    assert flow.page(state).kind is PageKind.PRACTICE and flow.practice_probe_pending(state)
    sub = flow.submit(state, 2, {"r1": "8", "r2": "1"})
    assert sub.trial == 2 and flow.page(sub.state).kind is PageKind.TRUST_SURVEY


# -- what a submission carries: status, reported trust; the trial slot ---------------------
def test_reaching_the_debrief_completes_and_a_cut_short_study_excludes():
    flow = Flow(P, ("baseline", "trust_preserved"))
    state = walk_to(flow, PageKind.PREFERENCE)
    assert flow.status(state) is None
    sub = flow.submit(state, state.position, {"preference": "Team A"})
    assert sub.state.position == flow.debrief and sub.status == "completed"
    p = parse_protocol(
        "attention_checks: {enabled: true, on_exclusion: end}\nmain: {trials_per_condition: 1}\n"
    )
    flow = Flow(p, ("baseline", "trust_preserved"))
    state = walk_to(flow, PageKind.ATTENTION)
    sub = flow.submit(state, state.position, {"attention_1": "3"})
    assert sub.status == "excluded"
    flagged = parse_protocol("attention_checks: {enabled: true}\nmain: {trials_per_condition: 1}\n")
    flow = Flow(flagged, ("baseline", "trust_preserved"))
    state = walk_to(flow, PageKind.ATTENTION)
    sub = flow.submit(state, state.position, {"attention_1": "3"})
    assert sub.state.excluded and sub.status is None  # flagged, keeps going


def test_the_trust_survey_submission_carries_trust_scaled_to_the_unit_interval():
    p = parse_protocol("surveys: {trust: {min: 1, max: 7}}\n")
    flow = Flow(p, ("baseline", "trust_preserved"))
    state = walk_to(flow, PageKind.TRUST_SURVEY)
    sub = flow.submit(state, state.position, {"r1": "7", "r2": "2"})
    assert sub.reported_trust == {"R1": 1.0, "R2": pytest.approx(1 / 6)}
    consent = flow.submit(flow.start, 0, {"agree": "yes"})
    assert consent.reported_trust is None and consent.status is None


def test_the_trial_slot_names_phase_index_condition_and_seed():
    flow = Flow(P, ("trust_preserved", "baseline"))
    a = make_assignment(P, 11, 1)
    state = walk_to(flow, PageKind.PRACTICE)
    slot = flow.trial_slot(state, a)
    assert (slot.phase, slot.index, slot.condition, slot.seed) == (
        "practice", 1, None, a.practice_seeds[0],
    )  # fmt: skip
    state = walk_to(flow, PageKind.TRIAL)
    state = flow.trial_finished(state, state.position)  # the second trial of the condition
    slot = flow.trial_slot(state, a)
    assert (slot.phase, slot.index, slot.condition, slot.block) == ("main", 2, "trust_preserved", 0)
    assert slot.seed == a.trial_seeds["trust_preserved"][1]
    with pytest.raises(FlowError):
        flow.trial_slot(flow.start, a)


def test_a_trailing_newline_is_not_part_of_a_valid_id():
    with pytest.raises(AnswerError):
        entry_params({"PROLIFIC_PID": "abc\n"})
    assert entry_params({"PROLIFIC_PID": "abc"}) == {"PROLIFIC_PID": "abc"}
