"""The codebook's value sets are the values the code defines and emits."""

from __future__ import annotations

from typing import get_args

from app.autonomy.strategies import Period
from app.data.export.columns import EVENTS, FITS, PARTICIPANTS, TRIALS, WINDOWS
from app.data.models import TrialStatus
from app.data.study_models import ParticipantStatus
from app.game.headless import play_trial
from app.study.grounding import FIT, THETA_POP
from app.trust.statistics import STATISTIC_NAMES


def enum(table, column):
    return table.column(column).enum


def test_the_status_columns_list_every_status_of_their_enum_and_nothing_else():
    assert enum(TRIALS, "status") == tuple(TrialStatus)
    assert enum(PARTICIPANTS, "status") == tuple(ParticipantStatus)
    assert enum(WINDOWS, "period") == get_args(Period)
    assert set(enum(PARTICIPANTS, "grounding")) == {FIT, THETA_POP}
    assert enum(FITS, "statistic") == STATISTIC_NAMES


def test_every_event_a_played_game_logs_is_in_the_events_vocabulary():
    types, actors = set(), set()
    for seed in range(3):
        game, _ = play_trial(seed, {"R1": 0.9, "R2": 0.1})
        types |= {e.type for e in game.relational_log}
        actors |= {e.sender for e in game.relational_log} | {
            e.receiver for e in game.relational_log
        }
    assert types and types <= set(enum(EVENTS, "type"))
    assert actors == set(enum(EVENTS, "sender")) == set(enum(EVENTS, "receiver"))
