"""Interaction data: the page's batches are checked and stored with their tick, refused whole
when bad, summarised per participant in the monitor (time hidden, blurs, round trip) and
exported as interactions.csv."""

from __future__ import annotations

import csv

from hypothesis import given
from hypothesis import strategies as st

from app.data.db import make_engine
from app.data.export.run import export
from app.study.interactions import summarise

from .conftest import add_account, login
from .test_outcomes import _code_of, _protocol
from .test_studies import _enter

BATCH = {
    "events": [
        {"kind": "load", "t": 5.0, "width": 1280, "height": 720},
        {"kind": "blur", "t": 900.0},
        {"kind": "hidden", "t": 1000.0, "tick": 40},
        {"kind": "visible", "t": 3500.0, "tick": 41},
        {"kind": "resize", "t": 4000.0, "width": 800, "height": 600},
        {"kind": "rtt", "value": 42.0, "t": 4100.0},
    ]
}


def test_a_batch_is_stored_summarised_and_exported(make_client, db_url, tmp_path, query):
    add_account(db_url)
    client = make_client(protocol=_protocol(tmp_path, "inter"))
    login(client)
    code = _code_of(_enter(client, "/study", "ia1"))
    page = client.get(f"/p/{code}", follow_redirects=True)
    assert f'data-interaction-url="/p/{code}/interactions"' in page.text
    assert "/js/interaction.js" in page.text
    r = client.post(f"/p/{code}/interactions", json=BATCH)
    assert r.status_code == 204, r.text
    rows = query(
        "select position, page, kind, tick, value, width, height, client_ms "
        "from interaction_events where kind != 'admission' order by id"
    )
    # the device report of the admission check came first, with the consent
    assert query("select position, page, kind, width from interaction_events where id = 1") == [
        (0, "consent", "admission", 1280)
    ]
    assert rows[2] == (1, "instructions", "hidden", 40, None, None, None, 1000.0)
    assert [r[2] for r in rows] == ["load", "blur", "hidden", "visible", "resize", "rtt"]
    # a bad batch: refused whole, with the reason; nothing of it is stored
    bad = client.post(
        f"/p/{code}/interactions",
        json={"events": [{"kind": "blur"}, {"kind": "teleport"}]},
    )
    assert bad.status_code == 422 and "events.1.kind" in bad.json()["detail"]
    too_many = client.post(f"/p/{code}/interactions", json={"events": [{"kind": "blur"}] * 61})
    assert too_many.status_code == 422
    assert client.post(f"/p/{code}/interactions", content=b"not json").status_code == 422
    assert query("select count(*) from interaction_events") == [(7,)]

    ((sid,),) = query("select id from studies where name = 'inter'")
    snapshot = client.get(f"/console/api/studies/{sid}/snapshot").json()
    (me,) = snapshot["participants"]
    assert (me["hidden_s"], me["blurs"], me["rtt_ms"]) == (2.5, 1, 42.0)

    engine = make_engine(db_url)
    try:
        export(engine, tmp_path / "out")
    finally:
        engine.dispose()
    with open(tmp_path / "out" / "interactions.csv", newline="") as f:
        exported = list(csv.DictReader(f))
    assert [(r["event"], r["kind"], r["tick"]) for r in exported][:1] == [("1", "admission", "")]
    assert [(r["event"], r["kind"], r["tick"]) for r in exported][3:5] == [
        ("4", "hidden", "40"),
        ("5", "visible", "41"),
    ]
    assert (tmp_path / "out" / "codebook.md").read_text().count("interactions.csv") >= 1

    client.post(f"/p/{code}/withdraw", data={"confirm": "yes"})
    assert client.post(f"/p/{code}/interactions", json=BATCH).status_code == 410


@given(st.lists(st.tuples(st.floats(0, 1e6), st.floats(0, 1e5)), max_size=8))
def test_time_hidden_is_the_sum_of_hidden_to_visible(spans):
    events, expected, t = [], 0.0, 0.0
    for gap, length in spans:
        t += gap
        events.append(("hidden", "p", t, None))
        t += length
        events.append(("visible", "p", t, None))
        expected += length / 1000.0
    assert summarise(events)["hidden_s"] == round(expected, 1)
    # a visible on another page (the tab came back on a new page) does not count
    assert summarise([("hidden", "a", 0.0, None), ("visible", "b", 9e3, None)])["hidden_s"] == 0
