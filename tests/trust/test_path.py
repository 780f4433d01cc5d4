"""StatisticsTracker.path (the batch statistics the design uses) equals the incremental tracker."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from app.trust.events import EVENT_TYPES, RelationalEvent
from app.trust.statistics import StatisticsTracker

from .conftest import ROBOTS, THETA

events_strategy = st.lists(
    st.tuples(
        st.integers(0, 400),
        st.sampled_from(("H", *ROBOTS, "X")),
        st.sampled_from(("H", *ROBOTS, "X")),
        st.sampled_from(EVENT_TYPES),
        st.sampled_from([1.0, 0.5, 2.0, 0.1]),
    ),
    max_size=60,
)


@settings(max_examples=200, deadline=None)
@given(raw=events_strategy, memory=st.sampled_from([5.0, 10.0, 30.0, math.inf]))
def test_path_equals_incremental_tracker(raw, memory):
    events = [
        RelationalEvent(t / 10, s, r, k, w) for t, s, r, k, w in sorted(raw, key=lambda x: x[0])
    ]
    batch = StatisticsTracker(ROBOTS, memory=memory).path(events)
    tracker = StatisticsTracker(ROBOTS, memory=memory)
    assert batch.shape == (len(events) + 1, 4, 5)
    np.testing.assert_array_equal(batch[0], tracker.endogenous())
    for n, event in enumerate(events, start=1):
        tracker.add(event)
        np.testing.assert_allclose(batch[n], tracker.endogenous(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            tracker.linear_predictors(THETA[:5]), tracker.endogenous() @ THETA[:5], atol=1e-12
        )
