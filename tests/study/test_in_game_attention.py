"""The in-game attention question as the study counts it: each missed question of a game is a
failed attention check (with `counts`), toward `max_failures`; past it the participant is
flagged, or sent to the debrief with outcome failed_attention (`on_exclusion: end`); the games
of the phases that ask it carry its times in their settings, the others none."""

from __future__ import annotations

from dataclasses import replace

import pytest

from app.study.flow import Flow, FlowState, PageKind
from app.study.protocol import Protocol, parse_protocol
from app.study.trials import game_settings

ORDER = ("baseline", "trust_preserved")


def protocol(**rule: object):
    fields = ", ".join(f"{k}: {v}" for k, v in rule.items())
    return parse_protocol(
        "main: {trials_per_condition: 2}\n"
        f"attention_checks: {{{fields}, in_game: {{enabled: true, at: [30, 10]}}}}\n"
    )


def at_first_main_game(flow: Flow) -> FlowState:
    position = next(i for i, p in enumerate(flow.pages) if p.kind is PageKind.TRIAL)
    return FlowState(position=position, practice_done=1, practice_probed=1)


@pytest.mark.parametrize("missed", [0, 1, 2])
def test_missed_questions_count_toward_the_rule_and_end_the_study(missed):
    flow = Flow(protocol(max_failures=1, on_exclusion="end"), ORDER)
    state = at_first_main_game(flow)
    new = flow.trial_finished(state, state.position, missed)
    assert new.attention_failures == missed
    if missed > 1:  # more than max_failures: the debrief, failed_attention
        assert new.position == flow.debrief and new.excluded
        assert flow.outcome(new) == "failed_attention"
    else:
        assert new.position == state.position + 1 and not new.excluded
        assert flow.outcome(new) is None


def test_flagging_goes_on_and_a_rule_that_does_not_count_ignores_misses():
    flag = Flow(protocol(on_exclusion="flag"), ORDER)
    state = at_first_main_game(flag)
    new = flag.trial_finished(state, state.position, 1)
    assert new.excluded and new.position == state.position + 1  # flagged, and on
    quiet = parse_protocol("attention_checks: {in_game: {enabled: true, counts: false}}\n")
    flow = Flow(quiet, ORDER)
    state = at_first_main_game(flow)
    assert flow.trial_finished(state, state.position, 3) == flow.trial_finished(
        state, state.position
    )


def test_a_practice_game_that_ends_the_study_counts_as_played():
    flow = Flow(parse_protocol("attention_checks: {on_exclusion: end, in_game: {enabled: true, "
                               "phases: [practice]}}\n"), ORDER)  # fmt: skip
    practice = next(i for i, p in enumerate(flow.pages) if p.kind is PageKind.PRACTICE)
    state = replace(FlowState(position=practice), practice_started=1)
    new = flow.trial_finished(state, practice, 1)
    assert new.position == flow.debrief and new.practice_done == 1


def test_only_the_asking_phases_games_carry_the_question():
    p = protocol(max_failures=0)
    main = game_settings(p, "main")
    assert main.presence_checks == [10.0, 30.0] and main.presence_window == 15.0
    assert game_settings(p, "practice").presence_checks == []
    assert game_settings(Protocol(), "main").presence_checks == []  # the paper's game
    with pytest.raises(Exception, match="at"):
        parse_protocol("attention_checks: {in_game: {at: [0]}}\n")
