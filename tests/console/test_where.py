"""Where-am-I and team names: every study page and the game page say the phase, the team and
"game k of n"; the names are counterbalanced apart from the conditions, crossed with the
order, stored per participant and exported."""

from __future__ import annotations

import csv
import re

from app.data.db import make_engine
from app.data.export.run import export
from app.study.flow import Flow, PageKind

from .test_outcomes import _code_of, _protocol
from .test_studies import _enter

WHERE = re.compile(r'<p class="study-where" data-where ([^>]*)>(.*?)</p>', re.S)


def where(html: str) -> tuple[dict[str, str], str]:
    m = WHERE.search(html)
    assert m, "no where-am-I line"
    attrs = dict(re.findall(r'data-([a-z]+)="([^"]*)"', m.group(1)))
    return attrs, re.sub(r"<[^>]+>", "", m.group(2))


def move_to(query, code: str, kind: PageKind, protocol, block: int = 0) -> str:
    """Put the participant on their first page of `kind` (block `block`); its URL."""
    ((order,),) = query(f"select condition_order from study_participants where code = '{code}'")
    import json

    flow = Flow(protocol, json.loads(order) if isinstance(order, str) else order)
    position = next(
        i for i, p in enumerate(flow.pages) if p.kind is kind and (p.block or 0) == block
    )
    query(f"update study_participants set position = {position} where code = '{code}'")
    return f"/p/{code}/{position}/{flow.pages[position].slug}"


def test_labels_are_crossed_with_orders_and_every_page_says_where(
    make_client, db_url, tmp_path, query
):
    from app.study.protocol import load_protocol

    path = _protocol(tmp_path, "where")
    protocol = load_protocol(path)
    client = make_client(protocol=path)
    codes = [_code_of(_enter(client, "/study", f"pw{i}")) for i in range(4)]
    rows = query("select code, order_row, assignment from study_participants order by id")
    import json

    got = [(r[1], json.loads(r[2])["label_row"], json.loads(r[2])["labels"]) for r in rows]
    a, b = (
        {"baseline": "Team A", "trust_preserved": "Team B"},
        {
            "baseline": "Team B",
            "trust_preserved": "Team A",
        },
    )
    assert got == [(0, 0, a), (1, 0, a), (0, 1, b), (1, 1, b)]

    # the practice game page: "Practice · game 1 (at most 2)"
    first = codes[0]
    client.post(f"/p/{first}/1/instructions", data={})
    game = client.get(f"/p/{first}", follow_redirects=True)
    assert 'id="play"' in game.text
    attrs, text = where(game.text)
    assert attrs == {"phase": "practice", "team": "", "game": "1", "games": "2"}
    assert text == "Practice · game 1 (at most 2)"

    # participant 3 meets the baseline (played first, order row 0) as "Team B"
    third = codes[2]
    url = move_to(query, third, PageKind.CONDITION_INTRO, protocol)
    page = client.get(url)
    assert "You now work with Team B" in page.text
    attrs, text = where(page.text)
    assert (attrs["phase"], attrs["team"]) == ("main", "Team B")
    assert text == "Main study · Team B (team 1 of 2)"
    game = client.post(url, data={}, follow_redirects=True)
    assert 'id="play"' in game.text
    attrs, text = where(game.text)
    assert text == "Main study · Team B (team 1 of 2) · game 1 of 1"
    url = move_to(query, third, PageKind.FLUENCY, protocol, block=1)
    assert where(client.get(url).text)[1] == "Main study · Team A (team 2 of 2)"
    assert "Working with Team A" in client.get(url).text

    # the preference is answered with the participant's names, stored as the condition id
    url = move_to(query, third, PageKind.PREFERENCE, protocol)
    client.post(url, data={"preference": "Team B"})
    assert query(
        "select a.value from survey_answers a join study_participants p on p.id = a.participant_id "
        f"where p.code = '{third}' and a.item = 'preference'"
    ) == [("baseline",)]
    debrief = client.get(f"/p/{third}", follow_redirects=True).text
    assert '<li data-condition="baseline"><strong>Team B</strong>' in debrief

    engine = make_engine(db_url)
    try:
        export(engine, tmp_path / "out", protocols={"where": protocol})
    finally:
        engine.dispose()
    with open(tmp_path / "out" / "participants.csv", newline="") as f:
        labels = {r["participant"]: r["team_labels"] for r in csv.DictReader(f)}
    assert labels[third] == "baseline=Team B|trust_preserved=Team A"
    assert labels[first] == "baseline=Team A|trust_preserved=Team B"
    with open(tmp_path / "out" / "trials.csv", newline="") as f:
        trials = [r for r in csv.DictReader(f) if r["participant"] == third]
    assert [(t["condition"], t["condition_label"], t["team_label"]) for t in trials] == [
        ("baseline", "Team A", "Team B")
    ]


def test_fixed_labels_keep_each_conditions_own(make_client, tmp_path, query):
    path = _protocol(tmp_path, "fixed")
    path.write_text(path.read_text().replace("main: {", "main: {label_order: fixed, "))
    client = make_client(protocol=path)
    for i in range(4):
        _code_of(_enter(client, "/study", f"pf{i}"))
    import json

    labels = [
        json.loads(a)["labels"] for (a,) in query("select assignment from study_participants")
    ]
    assert all(x == {"baseline": "Team A", "trust_preserved": "Team B"} for x in labels)
