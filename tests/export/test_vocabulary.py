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
    assert enum(FITS, "statistic")[: len(STATISTIC_NAMES)] == STATISTIC_NAMES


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


def _sources() -> dict[tuple[str, str], tuple[str, ...]]:
    """Each value set of the codebook and where its values are defined."""
    from app.constants import ROBOTS
    from app.data.export.schema import EXCLUDED_BY, TRUST_REPORT_SOURCES
    from app.data.models import AutonomySource, InputSource
    from app.data.study_models import (
        STORED_INTERACTION_KINDS,
        STORED_OUTCOMES,
        TRIAL_PHASES,
        VISITOR_OUTCOMES,
    )
    from app.game.inputs import CONTROL_KINDS, PARTICIPANT_KINDS
    from app.trust.dynamics import PARAMETER_NAMES, PARAMETER_SOURCES
    from app.trust.events import EVENT_TYPES, HUMAN
    from app.trust.grounding import GROUNDING_SOURCES
    from app.trust.outcomes import SEEN_KINDS
    from app.trust.registry import DYNAMICS, PAPER

    robots = tuple(ROBOTS)
    return {
        ("participants", "status"): tuple(ParticipantStatus),
        ("participants", "grounding"): GROUNDING_SOURCES,
        ("participants", "outcome"): STORED_OUTCOMES,
        ("participants", "excluded_by"): EXCLUDED_BY,  # app.data.export.reasons decides it
        ("trials", "phase"): TRIAL_PHASES,
        ("trials", "status"): tuple(TrialStatus),
        ("events", "sender"): (HUMAN, *robots),
        ("events", "receiver"): (HUMAN, *robots),
        ("events", "type"): EVENT_TYPES,
        ("inputs", "source"): tuple(InputSource),
        ("inputs", "kind"): tuple(sorted(PARTICIPANT_KINDS | CONTROL_KINDS)),
        ("windows", "robot"): robots,
        ("windows", "period"): get_args(Period),
        ("latent_trust", "robot"): robots,
        ("autonomy", "robot"): robots,
        ("autonomy", "source"): tuple(AutonomySource),
        ("outcomes", "robot"): robots,
        ("outcomes", "kind"): SEEN_KINDS,
        ("exposures", "robot"): robots,
        ("surveys", "robot"): robots,
        ("fits", "statistic"): PARAMETER_NAMES,  # the paper's six first
        ("fits", "source"): GROUNDING_SOURCES,
        ("fits", "model"): (PAPER, DYNAMICS),
        ("fits", "fit_source"): PARAMETER_SOURCES,
        ("trust", "receiver"): robots,
        ("trust", "phase"): TRIAL_PHASES,
        ("trust", "source"): TRUST_REPORT_SOURCES,  # the participant rows write them
        ("interactions", "kind"): STORED_INTERACTION_KINDS,
        ("visitor_outcomes", "outcome"): VISITOR_OUTCOMES,
    }


def test_every_value_set_of_the_codebook_is_its_source_exactly():
    """A new enum column, or a new value where one is defined, fails here until the codebook
    takes it from its source."""
    from app.data.export.columns import TABLES

    found = {
        (table.name, column.name): column.enum
        for table in TABLES
        for column in table.columns
        if column.enum is not None
    }
    sources = _sources()
    assert set(found) == set(sources)
    for key, values in found.items():
        assert tuple(values) == tuple(sources[key]), key


def test_the_logged_sources_of_inputs_and_autonomy_are_in_the_codebook():
    from app.data.export.columns import AUTONOMY, INPUTS
    from app.data.models import utcnow
    from app.game.inputs import Search, SetAutonomy
    from app.live.rooms.input_gate import Pending
    from app.live.rooms.tick_rows import _autonomy_row

    sources = set(enum(INPUTS, "source"))
    assert {Pending(1, Search(), utcnow()).source, Pending(None, Search(), utcnow()).source} == (
        sources
    )
    row = _autonomy_row(1, SetAutonomy("R1", 0.5), 5, 0.5)
    assert row["source"] in set(enum(AUTONOMY, "source"))
