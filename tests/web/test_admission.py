"""Admission rules before consent, on the real app and database: each rule turns a visitor away
with its own page and the screened_out outcome, counted in visitor_outcomes with the rule and
nothing else stored; an admitted visitor's consent stores their device report; a consent
posted without the check's report is sent to the check, nothing stored."""

from __future__ import annotations

import re

import pytest
from sqlalchemy import create_engine, text
from starlette.testclient import TestClient

from app.live.settings import LiveSettings
from app.study.admission import DeviceReport, judge, parse_report
from app.study.protocol import parse_protocol
from app.study.protocol.admission import Admission, Viewport
from app.web.config import Settings
from app.web.main import create_app
from tests.admission import AGREE, LAPTOP_REPORT

PROTOCOL = """\
name: admitted
admission:
  browsers: [firefox, chrome]
  max_rtt_ms: 300
  exclude_studies: [pilot-old]
outcomes:
  screened_out: {code: CSCRN42, redirect_url: "https://example.org/done?cc={code}&p={PROLIFIC_PID}"}
"""
FIREFOX = "Mozilla/5.0 (X11; Linux x86_64; rv:120.0) Gecko/20100101 Firefox/120.0"
SAFARI = (
    "Mozilla/5.0 (Macintosh; Intel Mac OS X 14_0) AppleWebKit/605.1.15 (KHTML, like Gecko) "
    "Version/17.0 Safari/605.1.15"
)
PHONE = {**LAPTOP_REPORT, "adm_fine_pointer": "0", "adm_hover": "0", "adm_touch_points": "5"}
SMALL = {**LAPTOP_REPORT, "adm_width": "900", "adm_height": "700"}
SLOW = {**LAPTOP_REPORT, "adm_rtt": "450"}


@pytest.fixture
def db(migrated_sqlite_url) -> str:
    """A migrated SQLite file (``tests/conftest.py``)."""
    return migrated_sqlite_url


@pytest.fixture
def client(db, tmp_path):
    path = tmp_path / "admitted.yaml"
    path.write_text(PROTOCOL)
    live = LiveSettings(writer="thread")
    app = create_app(Settings(database_url=db, protocol=path, live=live))
    with TestClient(app, headers={"User-Agent": FIREFOX}) as c:
        yield c


def sql(db: str, query: str) -> list[tuple]:
    engine = create_engine(db)
    try:
        with engine.connect() as conn:
            return [tuple(r) for r in conn.execute(text(query))]
    finally:
        engine.dispose()


def kind(r) -> str:
    return re.search(r'data-page-kind="([a-z_]+)"', r.text).group(1)


def test_the_check_runs_before_consent_and_admits_a_laptop(client, db):
    r = client.get("/study?PROLIFIC_PID=ok1")
    assert r.status_code == 200 and kind(r) == "admission"
    assert 'action="/study?PROLIFIC_PID=ok1"' in r.text and 'data-rtt-samples="5"' in r.text
    r = client.post("/study?PROLIFIC_PID=ok1", data={"step": "check", **LAPTOP_REPORT})
    assert r.status_code == 200 and kind(r) == "consent"
    for name, value in LAPTOP_REPORT.items():  # the report rides along to the consent
        assert f'<input type="hidden" name="{name}" value="{value}">' in r.text
    assert sql(db, "select count(*) from study_participants") == [(0,)]
    r = client.post("/study?PROLIFIC_PID=ok1", data=AGREE, follow_redirects=False)
    assert r.status_code == 303
    assert sql(db, "select kind, page, width, height, value from interaction_events") == [
        ("admission", "consent", 1280, 720, 20.0)
    ]
    assert sql(db, "select count(*) from visitor_outcomes") == [(0,)]


@pytest.mark.parametrize(
    ("form", "rule", "words", "reason"),
    [
        (PHONE, "keyboard", "touch screen only", "keyboard: touch-only device (5 touch points)"),
        (SMALL, "viewport", "900 × 700 pixels", "viewport: 900x700 below 1024x600"),
        (SLOW, "rtt", "450 ms", "rtt: 450 ms above 300 ms"),
    ],
)
def test_each_device_rule_has_its_page_and_its_count(client, db, form, rule, words, reason):
    r = client.post("/study?PROLIFIC_PID=x1", data={"step": "check", **form})
    assert r.status_code == 403 and f'data-rule="{rule}"' in r.text and words in r.text
    assert 'data-outcome="screened_out"' in r.text and 'data-outcome-code="CSCRN42"' in r.text
    assert 'href="https://example.org/done?cc=CSCRN42&amp;p=x1"' in r.text
    assert sql(db, "select outcome, reason from visitor_outcomes") == [("screened_out", reason)]
    # the same device on the consent (the hidden fields edited): refused again, nothing stored
    r = client.post("/study?PROLIFIC_PID=x1", data={**AGREE, **form}, follow_redirects=False)
    assert r.status_code == 403 and f'data-rule="{rule}"' in r.text
    assert sql(db, "select count(*) from study_participants") == [(0,)]
    assert sql(db, "select count(*) from visitor_outcomes") == [(2,)]


def test_the_browser_is_read_by_the_server(client, db):
    r = client.get("/study?PROLIFIC_PID=s1", headers={"User-Agent": SAFARI})
    assert r.status_code == 403 and 'data-rule="browser"' in r.text
    assert "your browser is Safari" in r.text and "firefox, chrome" in r.text
    # a consent from that browser with a laptop's report: still refused
    r = client.post("/study?PROLIFIC_PID=s1", data=AGREE, headers={"User-Agent": SAFARI})
    assert r.status_code == 403 and 'data-rule="browser"' in r.text
    assert sql(db, "select reason from visitor_outcomes") == [("browser: Safari",)] * 2
    assert sql(db, "select count(*) from study_participants") == [(0,)]


def test_a_consent_without_the_check_is_sent_to_the_check(client, db):
    r = client.post("/study?PROLIFIC_PID=n1", data={"agree": "yes"}, follow_redirects=False)
    assert r.status_code == 200 and kind(r) == "admission"
    forged = {**AGREE, "adm_width": "wide"}
    r = client.post("/study?PROLIFIC_PID=n1", data=forged, follow_redirects=False)
    assert r.status_code == 200 and kind(r) == "admission"
    assert sql(db, "select count(*) from study_participants") == [(0,)]
    assert sql(db, "select count(*) from visitor_outcomes") == [(0,)]


def test_participants_of_an_excluded_earlier_study_are_turned_away(client, db):
    engine = create_engine(db)
    with engine.begin() as conn:  # someone who took part in the earlier study
        conn.execute(
            text(
                "insert into study_participants (code, study, seed, order_row, condition_order,"
                " assignment, position, practice_started, practice_done, practice_probed,"
                " attention_failures, excluded, status, params, prolific_pid, completion_code,"
                " created_at, updated_at) values ('old1', 'pilot-old', 1, 0, '[]', '{}', 0, 0, 0,"
                " 0, 0, 0, 'completed', '{}', 'veteran', 'C', '2026-01-01', '2026-01-01')"
            )
        )
    engine.dispose()
    r = client.get("/study?PROLIFIC_PID=veteran")
    assert r.status_code == 403 and 'data-rule="earlier_study"' in r.text
    r = client.post("/study?PROLIFIC_PID=veteran", data=AGREE, follow_redirects=False)
    assert r.status_code == 403 and 'data-rule="earlier_study"' in r.text
    assert (
        sql(db, "select reason from visitor_outcomes")
        == [("earlier_study: took part in pilot-old",)] * 2
    )
    assert sql(db, "select count(*) from study_participants where study = 'admitted'") == [(0,)]
    # somebody else is admitted
    assert kind(client.get("/study?PROLIFIC_PID=newcomer")) == "admission"


def test_without_device_rules_there_is_no_check_page(db, tmp_path):
    path = tmp_path / "open.yaml"
    path.write_text("name: open\nadmission: {keyboard: false, min_viewport: null}\n")
    app = create_app(Settings(database_url=db, protocol=path, live=LiveSettings(writer="thread")))
    with TestClient(app) as c:
        r = c.get("/study")
        assert kind(r) == "consent" and "adm_width" not in r.text
        assert c.post("/study", data={"agree": "yes"}, follow_redirects=False).status_code == 303
    assert sql(db, "select count(*) from interaction_events") == [(0,)]


# -- the decision itself ----------------------------------------------------------------------
def report(**kw) -> DeviceReport:
    base = {"fine_pointer": True, "hover": True, "touch_points": 0, "width": 1280,
            "height": 720, "rtt_ms": 20.0}  # fmt: skip
    return DeviceReport(**{**base, **kw})


def test_the_rules_are_judged_in_order_at_their_bounds():
    a = Admission(min_viewport=Viewport(width=1024, height=600), max_rtt_ms=300)
    ok = {"user_agent": FIREFOX, "earlier_study": None}
    assert judge(a, report=report(), **ok) is None
    assert judge(a, report=report(width=1024, height=600, rtt_ms=300.0), **ok) is None
    assert judge(a, report=report(width=1023), **ok).rule == "viewport"
    assert judge(a, report=report(height=599), **ok).rule == "viewport"
    assert judge(a, report=report(rtt_ms=300.5), **ok).rule == "rtt"
    assert judge(a, report=report(rtt_ms=None), **ok).rule == "rtt"  # not measured: refused
    # a touch laptop with a trackpad has a fine pointer: admitted; a phone has none
    assert judge(a, report=report(touch_points=10), **ok) is None
    phone = report(fine_pointer=False, hover=False, touch_points=5, width=390, height=844)
    assert judge(a, report=phone, **ok).rule == "keyboard"  # the first rule that fails
    assert judge(a, report=None, **ok).rule == "unchecked"
    assert judge(a, report=None, device=False, **ok) is None
    earlier = judge(a, report=report(), user_agent=FIREFOX, earlier_study="pilot")
    assert earlier.rule == "earlier_study"
    assert judge(Admission(keyboard=False, min_viewport=None), report=None, **ok) is None


def test_a_report_is_parsed_whole_or_not_at_all():
    assert parse_report(LAPTOP_REPORT) == report()
    assert parse_report({**LAPTOP_REPORT, "adm_rtt": ""}) == report(rtt_ms=None)
    for bad in ({"adm_hover": "yes"}, {"adm_width": "-3"}, {"adm_width": "1e3"},
                {"adm_rtt": "fast"}, {"adm_rtt": "-1"}, {"adm_touch_points": ""}):  # fmt: skip
        assert parse_report({**LAPTOP_REPORT, **bad}) is None, bad
    assert parse_report({}) is None
    assert parse_report(report(rtt_ms=12.5).fields()) == report(rtt_ms=12.5)


def test_protocol_admission_settings_are_checked():
    p = parse_protocol("admission: {browsers: [chrome], max_rtt_ms: 250, exclude_studies: [a]}")
    assert p.admission.browsers == ["chrome"] and p.admission.max_rtt_ms == 250
    assert p.admission.min_viewport == Viewport(width=1024, height=600)  # the default stays
    for bad in ("admission: {browsers: []}", "admission: {max_rtt_ms: 0}",
                "admission: {min_viewport: {width: 50, height: 600}}",
                "admission: {keyboard: maybe}", "admission: {phones: true}"):  # fmt: skip
        with pytest.raises(Exception, match="admission"):
            parse_protocol(bad)
