"""A websocket's own message window follows the moving-window rule of the shared limiter."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st
from limits import parse

from app.web.limits import OwnWindow


@given(
    amount=st.integers(1, 6),
    seconds=st.sampled_from([1, 2, 60]),
    gaps=st.lists(st.floats(0, 1.5, allow_nan=False), min_size=1, max_size=60),
)
def test_a_hit_is_allowed_iff_fewer_than_amount_were_allowed_within_the_window(
    amount, seconds, gaps
):
    unit = {1: "second", 2: "2 seconds", 60: "minute"}[seconds]
    window = OwnWindow(parse(f"{amount}/{unit}"))
    allowed: list[float] = []
    now = 100.0
    for gap in gaps:
        now += gap
        expected = sum(1 for t in allowed if now - t <= seconds) < amount
        assert window.hit(now) is expected
        if expected:
            allowed.append(now)


def test_a_refused_hit_does_not_count():
    window = OwnWindow(parse("2/second"))
    assert window.hit(0.0) and window.hit(0.5)
    assert not window.hit(0.9) and not window.hit(1.0)  # the end of the window is included
    assert window.hit(1.01)  # the hit at 0.0 has left; the refused ones never counted
    assert not window.hit(1.2)
