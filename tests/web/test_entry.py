"""The study link: nothing is stored before consent, and bad crowdsourcing ids are refused.

A visit of `/study` (a link preview, a curious click, a participant who reads the consent and
leaves) is the consent page and nothing else: no participant, no session, no counterbalancing
row. Agreeing creates the participant with their consent in one transaction. Empty, repeated or
malformed `PROLIFIC_PID`/`STUDY_ID`/`SESSION_ID` get the refusal page and change nothing.
Real app, real SQLite file, through Starlette's TestClient.
"""

from __future__ import annotations

import json
import re
import string

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sqlalchemy import create_engine, text
from starlette.testclient import TestClient

from app.live.settings import LiveSettings
from app.study.flow import AnswerError, entry_params
from app.web.config import Settings
from app.web.main import create_app
from tests.admission import AGREE, LAPTOP_REPORT, through_check

TABLES = ("study_participants", "participant_sessions", "study_transitions", "survey_answers")


@pytest.fixture
def db(migrated_sqlite_url):
    """A migrated SQLite file (``tests/conftest.py``): what the server's start makes of an empty
    one, without running the migrations again per test."""
    return migrated_sqlite_url


@pytest.fixture
def client(db):
    with TestClient(create_app(Settings(database_url=db, live=LiveSettings(writer="thread")))) as c:
        yield c


@pytest.fixture
def rows(db):
    engine = create_engine(db)

    def count() -> dict[str, int]:
        with engine.connect() as conn:
            return {t: conn.execute(text(f"select count(*) from {t}")).scalar() for t in TABLES}

    def sql(query: str) -> list[tuple]:
        with engine.connect() as conn:
            return [tuple(r) for r in conn.execute(text(query))]

    count.sql = sql
    yield count
    engine.dispose()


NOTHING = dict.fromkeys(TABLES, 0)


def consent_form(r, client=None) -> str:
    """The consent page's form action (through the admission check with a laptop's report)."""
    if client is not None:
        r = through_check(client, r)
    assert r.status_code == 200 and 'data-page-kind="consent"' in r.text, r.text[:300]
    return re.search(r'<form method="post" action="([^"]+)"', r.text).group(1).replace("&amp;", "&")


def test_visits_without_consent_store_nothing(client, rows):
    for params in ({}, {"PROLIFIC_PID": "p1", "STUDY_ID": "s", "SESSION_ID": "x"}, {}):
        for _ in range(3):
            consent_form(client.get("/study", params=params, follow_redirects=False), client)
    assert rows() == NOTHING
    # reading the consent page and refusing: the page again with the reason, still nothing
    r = client.post("/study?PROLIFIC_PID=p1", data=LAPTOP_REPORT)
    assert r.status_code == 422 and 'data-page-kind="consent"' in r.text
    assert "you must agree" in r.text and rows() == NOTHING


def test_consent_creates_the_participant_with_their_consent(client, rows):
    action = consent_form(
        client.get("/study", params={"PROLIFIC_PID": "p2", "STUDY_ID": "s9"}), client
    )
    assert action == "/study?PROLIFIC_PID=p2&STUDY_ID=s9"
    r = client.post(action, data=AGREE, follow_redirects=False)
    assert r.status_code == 303 and re.fullmatch(r"/p/[\w-]+/1/instructions", r.headers["location"])
    assert rows() == {**NOTHING, "study_participants": 1, "participant_sessions": 1,
                      "study_transitions": 2, "survey_answers": 1}  # fmt: skip
    ((params, position, status),) = rows.sql(
        "select params, position, status from study_participants"
    )
    assert '"PROLIFIC_PID": "p2"' in params and '"STUDY_ID": "s9"' in params
    assert (position, status) == (1, "active")
    assert rows.sql("select item, value from survey_answers") == [("consent", "yes")]
    # the same recruitment id again (a second tab, a double click): the same participant
    again = client.post(action, data=AGREE, follow_redirects=False)
    assert again.headers["location"] == r.headers["location"]
    back = client.get("/study", params={"PROLIFIC_PID": "p2"}, follow_redirects=False)
    assert back.status_code == 303 and back.headers["location"] == r.headers["location"]
    assert rows()["study_participants"] == 1


def test_bare_visits_hold_no_counterbalancing_row(client, rows):
    """Visits that never consent take no order: the first two who consent get both orders."""
    for _ in range(5):
        consent_form(client.get("/study"), client)
    for _ in range(2):
        client.post("/study", data=AGREE)
        for _ in range(3):
            consent_form(client.get("/study"), client)
    orders = rows.sql("select order_row, condition_order from study_participants order by id")
    assert [o for o, _ in orders] == [0, 1]
    assert orders[0][1] != orders[1][1]


@pytest.mark.parametrize(
    ("query", "words"),
    [
        ("PROLIFIC_PID=", "PROLIFIC_PID is empty"),
        ("PROLIFIC_PID=abc&STUDY_ID=", "STUDY_ID is empty"),
        ("PROLIFIC_PID=abc&SESSION_ID=", "SESSION_ID is empty"),
        ("PROLIFIC_PID=a&PROLIFIC_PID=b", "PROLIFIC_PID is given more than once"),
        ("PROLIFIC_PID=%3Cscript%3E", "PROLIFIC_PID must be 1-64 letters"),
        ("PROLIFIC_PID=%7B%7B%25PROLIFIC_PID%25%7D%7D", "PROLIFIC_PID must be 1-64 letters"),
        ("PROLIFIC_PID=" + "a" * 65, "PROLIFIC_PID must be 1-64 letters"),
        ("PROLIFIC_PID=a%20b", "PROLIFIC_PID must be 1-64 letters"),
    ],
)
def test_bad_crowdsourcing_parameters_are_refused_and_change_nothing(client, rows, query, words):
    for r in (client.get(f"/study?{query}"), client.post(f"/study?{query}", data=AGREE)):
        assert r.status_code == 400 and r.headers["content-type"].startswith("text/html")
        assert "This study link is not valid" in r.text and words in r.text
        assert "/static/css/pages.css" in r.text  # the shared, styled message page
    assert rows() == NOTHING


def test_other_parameters_are_ignored(client, rows):
    action = consent_form(client.get("/study?PROLIFIC_PID=p3&utm_source=mail&x="), client)
    assert action == "/study?PROLIFIC_PID=p3"


_OK = string.ascii_letters + string.digits + "._-"


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=70))
def test_entry_params_accept_exactly_the_documented_ids(value):
    valid = 1 <= len(value) <= 64 and all(c in _OK for c in value)
    try:
        got = entry_params([("PROLIFIC_PID", value), ("other", "x")])
    except AnswerError as exc:
        assert not valid and set(exc.errors) == {"PROLIFIC_PID"}
    else:
        assert valid and got == {"PROLIFIC_PID": value}


def test_the_debrief_says_which_team_was_which(client, rows):
    """Two participants with the two orders, moved to the debrief: each page names both teams
    in the order that participant met them, with what each team's robots did."""
    from app.study.flow import Flow
    from app.study.protocol import load_protocol

    protocol = load_protocol(None)
    codes = []
    for _ in range(2):
        r = client.post("/study", data=AGREE, follow_redirects=False)
        codes.append(r.headers["location"].split("/")[2])
    engine = create_engine(client.app.state.settings.database_url)
    with engine.begin() as conn:
        for code in codes:
            order = conn.execute(
                text("select condition_order from study_participants where code = :c"), {"c": code}
            ).scalar()
            last = len(Flow(protocol, json.loads(order)).pages) - 1
            conn.execute(text("update study_participants set position = :p where code = :c"),
                         {"p": last, "c": code})  # fmt: skip
    engine.dispose()
    seen = []
    for code in codes:
        page = client.get(f"/p/{code}", follow_redirects=True).text
        assert 'data-page-kind="debrief"' in page
        key = re.findall(
            r'<li data-condition="(\w+)"><strong>([^<]+)</strong> \(you played it (\w+)\): ([^<]+)</li>',
            page,
        )
        assert [(c, when) for c, _, when, _ in key] in (
            [("baseline", "first"), ("trust_preserved", "second")],
            [("trust_preserved", "first"), ("baseline", "second")],
        )
        labels = {c: label for c, label, _, _ in key}
        assert labels == {"baseline": "Team A", "trust_preserved": "Team B"}
        texts = {c: t for c, _, _, t in key}
        assert "fixed level of autonomy" in texts["baseline"]
        assert "inferred your trust" in texts["trust_preserved"]
        seen.append(key[0][0])
    assert sorted(seen) == ["baseline", "trust_preserved"]  # both orders were shown
