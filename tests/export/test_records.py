"""The export's records are named as the columns they fill, and its row builders are pure:
given records, they make rows without a database."""

from __future__ import annotations

from collections import Counter
from datetime import UTC, datetime

import pytest

from app.data.export import columns
from app.data.export.participant_rows import page_table, trust_table
from app.data.export.scope import ParticipantRef, Scope, StudyInfo, TrialRef, in_columns
from app.data.export.trial_rows import autonomy_table, event_table, input_table
from app.data.repositories import export_logs as logs
from app.data.repositories import exports


@pytest.mark.parametrize(
    ("record", "table", "n"),
    [
        (logs.EventRecord, columns.EVENTS, 9),  # every field is a column, in order
        (logs.InputRecord, columns.INPUTS, 10),
        (logs.GameEventRecord, columns.GAME_EVENTS, 6),
        (logs.WindowRecord, columns.WINDOWS, 5),  # then the posterior's points
        (logs.LatentRecord, columns.LATENT_TRUST, 6),  # then the model's fields
        (logs.AutonomyRecord, columns.AUTONOMY, 3),  # then the change's number
    ],
)
def test_a_log_record_names_the_columns_it_fills(record, table, n):
    assert record._fields[:n] == table.header[1 : n + 1]


def _scope() -> tuple[Scope, TrialRef]:
    p = ParticipantRef(7, "P7", "s")
    ref = TrialRef(3, p, 1, "practice", None, None, None, 0, 11, None)
    counts = {name: Counter({3: 1}) for name in exports.LOG_TABLES}
    return Scope([p], [ref], {"s": StudyInfo(probe_scale=(0.0, 10.0))}, counts), ref


def test_the_streamed_builders_turn_records_into_rows():
    _, ref = _scope()
    at = datetime(2026, 1, 2, 3, 4, 5)
    event = logs.EventRecord(1.5, "H", "R1", "inquire", 1.0, 15, 0, "where?", None)
    assert list(event_table([(ref, [event])])) == [(3, *event)]
    given = logs.InputRecord(15, 0, 1.5, 4, "human", "command", True, None, {"b": 1, "a": 2}, at)
    assert list(input_table([(ref, [given])])) == [
        (3, 15, 0, 1.5, 4, "human", "command", True, None, '{"a":2,"b":1}', at.replace(tzinfo=UTC))
    ]
    changes = [
        logs.AutonomyRecord(0, 0.0, "R1", 0.5, [], "initial"),
        logs.AutonomyRecord(0, 0.0, "R1", 0.7, ["apology"], "controller"),
    ]
    assert list(autonomy_table([(ref, changes)])) == [
        (3, 0, 0.0, "R1", 1, 0.5, "none", "initial"),
        (3, 0, 0.0, "R1", 2, 0.7, "apology", "controller"),
    ]


def test_the_participant_builders_turn_records_into_rows():
    scope, _ = _scope()
    t0, t1 = datetime(2026, 1, 1, 10, 0, 0, tzinfo=UTC), datetime(2026, 1, 1, 10, 0, 30, tzinfo=UTC)
    visits = {7: [exports.PageVisitRecord(7, 0, "consent", "entered", t0),
                  exports.PageVisitRecord(7, 1, "practice-1", "next", t1)]}  # fmt: skip
    assert list(page_table(scope, visits)) == [
        ("P7", 1, 0, "consent", "consent", "entered", t0, t1, 30.0),
        ("P7", 2, 1, "practice-1", "practice", "next", t1, None, None),
    ]
    probes = [
        exports.ProbeAnswer(7, "practice", None, 0, "r1", 5.0),
        exports.ProbeAnswer(7, "practice", None, 0, "r2", 10.0),
    ]
    assert list(trust_table(scope, {}, probes)) == [
        (3, "R1", 0.5, "P7", "practice", "probe"),
        (3, "R2", 1.0, "P7", "practice", "probe"),
    ]


def test_a_row_by_column_name_must_name_every_column_and_no_other():
    assert in_columns(("a", "b"), {"b": 2, "a": 1}) == (1, 2)
    with pytest.raises(KeyError):
        in_columns(("a", "b"), {"a": 1, "c": 2})
    with pytest.raises(ValueError, match="not in the file"):
        in_columns(("a",), {"a": 1, "c": 2})
