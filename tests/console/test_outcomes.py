"""Outcomes: every way a participation ends has its own code, redirect and words; it is stored
with the participant, counted in the console and exported."""

from __future__ import annotations

import csv

import pytest

from app.data.db import make_engine
from app.data.export.run import export
from app.study.protocol import ProtocolError, parse_protocol

from .conftest import add_account, login
from .test_studies import SMALL, _create, _enter

PRO = "https://app.prolific.com/submissions/complete?cc={code}&p={PROLIFIC_PID}"


def _protocol(tmp_path, name: str, extra: str = ""):
    path = tmp_path / f"{name}.yaml"
    path.write_text(SMALL.format(name=name) + extra)
    return path


def _code_of(moved) -> str:
    assert moved.status_code == 303, moved.text
    return moved.headers["location"].split("/")[2]


def _participants_csv(db_url: str, out) -> list[dict[str, str]]:
    engine = make_engine(db_url)
    try:
        export(engine, out)
    finally:
        engine.dispose()
    with open(out / "participants.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_withdrawn_shows_its_code_redirect_and_words_and_is_stored_and_exported(
    make_client, db_url, tmp_path, query
):
    extra = f"outcomes:\n  withdrawn: {{code: CWD1, redirect_url: '{PRO}', action: return}}\n"
    client = make_client(protocol=_protocol(tmp_path, "wd-code", extra))
    code = _code_of(_enter(client, "/study", "pw1"))
    bye = client.post(f"/p/{code}/withdraw", data={"confirm": "yes"})
    assert bye.status_code == 200
    assert 'data-outcome="withdrawn"' in bye.text and 'data-outcome-code="CWD1"' in bye.text
    assert "Please enter this code" in bye.text
    assert 'href="https://app.prolific.com/submissions/complete?cc=CWD1&amp;p=pw1"' in bye.text
    assert query("select status, outcome, outcome_code from study_participants") == [
        ("withdrawn", "withdrawn", "CWD1")
    ]
    # every later visit shows the same page
    again = client.get(f"/p/{code}")
    assert 'data-outcome-code="CWD1"' in again.text
    (row,) = _participants_csv(db_url, tmp_path / "out")
    assert (row["outcome"], row["outcome_code"], row["status"]) == (
        "withdrawn",
        "CWD1",
        "withdrawn",
    )


def test_without_a_code_the_withdrawal_says_to_return_the_submission(
    make_client, db_url, tmp_path, query
):
    client = make_client(protocol=_protocol(tmp_path, "wd-plain"))
    code = _code_of(_enter(client, "/study", "pw2"))
    bye = client.post(f"/p/{code}/withdraw", data={"confirm": "yes"})
    assert "data-outcome-code" not in bye.text and "data-redirect" not in bye.text
    assert "Return submission" in bye.text and "You have withdrawn" in bye.text
    assert query("select outcome, outcome_code from study_participants") == [("withdrawn", None)]


def test_an_idle_participant_times_out_on_return_and_by_the_sweep(
    make_client, db_url, tmp_path, query
):
    extra = "outcomes:\n  timed_out: {code: CTIME9, action: return}\n"
    client = make_client(protocol=_protocol(tmp_path, "idle", extra))
    first = _code_of(_enter(client, "/study", "pi1"))
    second = _code_of(_enter(client, "/study", "pi2"))
    fresh = _code_of(_enter(client, "/study", "pi3"))
    # two of them made their last move two hours ago (dropout_after_minutes: 60)
    query(
        "update study_participants set updated_at = datetime('now', '-2 hours') "
        f"where code in ('{first}', '{second}')"
    )
    page = client.get(f"/p/{first}", follow_redirects=True)
    assert "Your session has ended" in page.text and "more than 60 minutes" in page.text
    assert 'data-outcome="timed_out"' in page.text and 'data-outcome-code="CTIME9"' in page.text
    # nothing can be submitted any more
    assert client.post(f"/p/{first}/1/instructions", data={}).text.count("CTIME9") >= 1
    service = client.app.state.studies.default
    assert client.portal.call(service.time_out_idle) == [second]
    assert client.portal.call(service.time_out_idle) == []
    rows = query("select code, status, outcome, outcome_code from study_participants order by id")
    assert rows == [
        (first, "dropped", "timed_out", "CTIME9"),
        (second, "dropped", "timed_out", "CTIME9"),
        (fresh, "active", None, None),
    ]
    reasons = query(
        "select t.reason from study_transitions t join study_participants p "
        f"on p.id = t.participant_id where p.code = '{first}' order by t.id"
    )
    assert reasons[-1] == ("timed out: no move for 60 min",)
    exported = {r["participant"]: r for r in _participants_csv(db_url, tmp_path / "out")}
    assert exported[second]["outcome"] == "timed_out"
    assert exported[fresh]["outcome"] == ""


ATTENTION = """\
attention_checks:
  enabled: true
  on_exclusion: end
  items: [{id: att1, text: "Please answer 7 here.", expected: 7, after: instructions}]
outcomes:
  failed_attention: {code: CATT3, action: review}
"""


def test_a_failed_attention_check_ends_with_its_own_code(make_client, db_url, tmp_path, query):
    client = make_client(protocol=_protocol(tmp_path, "att", ATTENTION))
    code = _code_of(_enter(client, "/study", "pa1"))
    page = client.get(f"/p/{code}", follow_redirects=True)
    assert 'data-page-kind="instructions"' in page.text
    page = client.post(f"/p/{code}/1/instructions", data={}, follow_redirects=True)
    assert 'data-page-kind="attention"' in page.text
    end = client.post(f"/p/{code}/2/attention-att1", data={"att1": "3"}, follow_redirects=True)
    assert 'data-page-kind="debrief"' in end.text
    assert 'data-outcome="failed_attention"' in end.text and 'data-outcome-code="CATT3"' in end.text
    assert "the researchers will review your submission" in end.text
    assert query("select status, outcome, outcome_code from study_participants") == [
        ("excluded", "failed_attention", "CATT3")
    ]


def test_a_full_study_counts_the_visitor_and_shows_its_outcome(logged_in, query):
    extra = "outcomes:\n  study_full: {code: CFULL5, action: return}\n"
    _create(logged_in, SMALL.format(name="full-a") + extra, target_completers="1")
    assert _enter(logged_in, "/study/full-a", "f0").status_code == 303
    query("update study_participants set status = 'completed' where study = 'full-a'")
    before = query("select count(*) from study_participants")
    full = logged_in.get("/study/full-a?PROLIFIC_PID=f1&STUDY_ID=s&SESSION_ID=x")
    assert full.status_code == 410 and 'data-outcome="study_full"' in full.text
    assert 'data-outcome-code="CFULL5"' in full.text
    assert query("select count(*) from study_participants") == before  # nobody new
    assert query("select study, outcome, reason from visitor_outcomes") == [
        ("full-a", "study_full", "target of completers reached")
    ]
    ((sid,),) = query("select id from studies where name = 'full-a'")
    snapshot = logged_in.get(f"/console/api/studies/{sid}/snapshot").json()
    assert snapshot["outcomes"]["study_full"] == 1
    page = logged_in.get(f"/console/studies/{sid}")
    assert 'data-outcome-row="study_full"' in page.text and "<code>CFULL5</code>" in page.text


def test_the_console_counts_outcomes(make_client, db_url, tmp_path, query):
    add_account(db_url)
    client = make_client(protocol=_protocol(tmp_path, "count"))
    login(client)
    code = _code_of(_enter(client, "/study", "pc1"))
    _code_of(_enter(client, "/study", "pc2"))
    client.post(f"/p/{code}/withdraw", data={"confirm": "yes"})
    ((sid,),) = query("select id from studies where name = 'count'")
    snapshot = client.get(f"/console/api/studies/{sid}/snapshot").json()
    assert snapshot["outcomes"] == {
        "completed": 0,
        "failed_attention": 0,
        "timed_out": 0,
        "withdrawn": 1,
        "screened_out": 0,
        "study_full": 0,
    }
    by_code = {p["code"]: p for p in snapshot["participants"]}
    assert by_code[code]["outcome"] == "withdrawn"


def test_outcome_settings_are_checked():
    p = parse_protocol("completion: {code: ABC}\noutcomes: {timed_out: {code: T1, action: return}}")
    assert p.outcome("completed").code == "ABC" and p.outcome("timed_out").code == "T1"
    assert p.outcome("withdrawn").instructions(False).startswith("Please return your submission")
    with pytest.raises(ProtocolError, match="differ: give it in one place"):
        parse_protocol(
            "completion: {code: ABC}\noutcomes: {completed: {code: XYZ, action: approve}}"
        )
    with pytest.raises(ProtocolError, match=r":3: .*http\(s\)"):
        parse_protocol(
            "outcomes:\n  withdrawn:\n    redirect_url: 'javascript:x'\n    action: return\n"
        )
    with pytest.raises(ProtocolError, match=r"withdrawn\.action: Input should be 'approve'"):
        parse_protocol("outcomes: {withdrawn: {action: bribe}}")
    # an outcome without an action takes its own
    p = parse_protocol("outcomes: {screened_out: {code: S1}, timed_out: {code: T2}}")
    assert (p.outcome("screened_out").action, p.outcome("timed_out").action) == (
        "screen_out",
        "return",
    )
    with pytest.raises(ProtocolError, match=r"outcomes\.bored"):
        parse_protocol("outcomes: {bored: {code: B}}")
