"""Team names counterbalanced apart from the conditions: the rotation, the row a newcomer
gets, and the flow's preference answered with the participant's own names."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from app.study.flow import Flow, FlowState, PageKind, choose_label_row, team_labels
from app.study.protocol import parse_protocol

THREE = """\
main:
  conditions:
    - {id: baseline, strategy: baseline, label: Team A}
    - {id: tp, strategy: trust_preserved, label: Team B}
    - {id: fr, strategy: fixed_repair, label: Team C}
"""


def test_the_labels_rotate_over_the_conditions():
    p = parse_protocol("name: labels\n")
    assert team_labels(p, 0) == {"baseline": "Team A", "trust_preserved": "Team B"}
    assert team_labels(p, 1) == {"baseline": "Team B", "trust_preserved": "Team A"}
    assert team_labels(p, 2) == team_labels(p, 0)
    fixed = parse_protocol("main: {label_order: fixed}")
    assert team_labels(fixed, 1) == {"baseline": "Team A", "trust_preserved": "Team B"}


@given(st.integers(0, 2))
def test_over_k_rows_every_label_names_every_condition_once(start):
    p = parse_protocol(THREE)
    rows = [team_labels(p, start + r) for r in range(3)]
    for cid in ("baseline", "tp", "fr"):
        assert sorted(row[cid] for row in rows) == ["Team A", "Team B", "Team C"]
    for row in rows:  # a participant's teams all have different names
        assert len(set(row.values())) == 3


@given(st.lists(st.integers(0, 20), min_size=2, max_size=4))
def test_a_newcomer_gets_the_least_used_label_row(load):
    row = choose_label_row(load)
    assert load[row] == min(load) and row == load.index(min(load))


def test_the_preference_is_answered_with_the_participants_names():
    p = parse_protocol("name: labels\n")
    flow = Flow(p, ("baseline", "trust_preserved"), team_labels(p, 1))
    state = FlowState(
        position=next(i for i, pg in enumerate(flow.pages) if pg.kind is PageKind.PREFERENCE)
    )
    # "Team A" is the trust-preserved team for this participant
    assert flow.submit(state, state.position, {"preference": "Team A"}).answers == {
        "preference": "trust_preserved"
    }
    assert flow.label("baseline") == "Team B"
