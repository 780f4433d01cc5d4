"""The incremental tracker equals the statistics computed from their definition (SPEC §3)."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from app.trust.events import EVENT_TYPES, RelationalEvent
from app.trust.statistics import STATISTIC_NAMES, StatisticsTracker, dyads_for

ROBOTS = ("R1", "R2")
ACTORS = ("H", *ROBOTS)


def brute_force(history, memory, trust):
    """Statistics after the last event of `history`, straight from the definition."""
    t_n = history[-1].time if history else 0.0

    def mu(match):
        return sum(e.weight for e in history if t_n - memory < e.time <= t_n and match(e))

    rows = []
    for i, j, k in dyads_for(ROBOTS):
        rows.append(
            [
                float(k == "inquire"),
                float(k == "instruct"),
                mu(lambda e, d=(i, j, k): (e.sender, e.receiver, e.type) == d),
                mu(lambda e, pair=(j, i): (e.sender, e.receiver) == pair),
                mu(lambda e, i=i: e.sender == i and e.type == "instruct"),
                trust[j],
            ]
        )
    return np.array(rows)


event_lists = st.lists(
    st.tuples(
        st.integers(0, 400),  # time in tenths of a second: ties happen
        st.sampled_from(ACTORS),
        st.sampled_from(ACTORS),
        st.sampled_from(EVENT_TYPES),
        st.sampled_from([1.0, 0.5, 2.0]),
    ),
    max_size=60,
)


@settings(max_examples=200, deadline=None)
@given(raw=event_lists, memory=st.sampled_from([5.0, 10.0, 30.0, math.inf]))
def test_tracker_matches_definition_after_every_event(raw, memory):
    events = [
        RelationalEvent(t / 10, s, r, k, w) for t, s, r, k, w in sorted(raw, key=lambda x: x[0])
    ]
    trust = {"R1": 0.3, "R2": 0.8}
    tracker = StatisticsTracker(ROBOTS, memory=memory)
    np.testing.assert_allclose(tracker.statistics(trust), brute_force([], memory, trust))
    for n, event in enumerate(events, start=1):
        tracker.add(event)
        np.testing.assert_allclose(
            tracker.statistics(trust), brute_force(events[:n], memory, trust), atol=1e-12
        )


def test_window_is_half_open_at_its_far_end():
    tracker = StatisticsTracker(ROBOTS, memory=30.0)
    tracker.add(RelationalEvent(0.0, "H", "R1", "inquire"))
    tracker.add(RelationalEvent(29.9, "R1", "H", "report"))
    assert tracker.endogenous()[0, STATISTIC_NAMES.index("inertia")] == 1.0
    tracker.add(RelationalEvent(30.0, "R2", "H", "report"))  # t = 0 falls out: (0, 30]
    assert tracker.endogenous()[0, STATISTIC_NAMES.index("inertia")] == 0.0
    assert tracker.endogenous()[0, STATISTIC_NAMES.index("reciprocity")] == 1.0


def test_events_out_of_order_are_refused():
    tracker = StatisticsTracker(ROBOTS)
    tracker.add(RelationalEvent(5.0, "H", "R1", "inquire"))
    try:
        tracker.add(RelationalEvent(4.0, "H", "R1", "inquire"))
    except ValueError as exc:
        assert "time order" in str(exc)
    else:
        raise AssertionError("out-of-order event accepted")
