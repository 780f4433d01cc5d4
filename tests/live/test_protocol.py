"""Protocol parsing and view diffs, without a server."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.live.rooms.messages import (
    InputMessage,
    PingMessage,
    ProtocolError,
    diff_view,
    parse_client_message,
)


def test_parses_valid_messages():
    msg = parse_client_message('{"v":1,"type":"input","seq":3,"input":{"kind":"search"}}')
    assert isinstance(msg, InputMessage) and msg.seq == 3 and msg.input == {"kind": "search"}
    assert isinstance(parse_client_message('{"v":1,"type":"ping"}'), PingMessage)


def test_error_keeps_the_seq_when_there_is_one():
    with pytest.raises(ProtocolError) as exc:
        parse_client_message('{"v":1,"type":"input","seq":4,"input":"x"}')
    assert (exc.value.code, exc.value.seq) == ("malformed", 4)
    assert exc.value.to_message().model_dump()["seq"] == 4


values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.text(max_size=3),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=2), inner, max_size=3)
    ),
    max_leaves=8,
)
views = st.dictionaries(st.sampled_from(list("abcdef")), values, max_size=6)


@settings(deadline=None)
@given(views, views)
def test_applying_the_diff_gives_the_new_view(old, new):
    keys = set(old) | set(new)
    new = {k: new.get(k) for k in keys}  # views keep their keys
    merged = dict(old)
    merged.update(diff_view(old, new))
    assert merged == new
    assert set(diff_view(old, new)) == {k for k in keys if old.get(k, object()) != new[k]}
