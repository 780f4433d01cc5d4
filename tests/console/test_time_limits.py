"""Time limits: per page kind and on the whole session, shown as a countdown, enforced by the
server on the participant's next request and by the sweep, logged as the reason of the move."""

from __future__ import annotations

import re

from .test_outcomes import _code_of, _protocol
from .test_studies import _enter

LIMITS = """\
time_limits:
  session_minutes: 30
  pages: {instructions: 5, survey: 4}
"""
COUNTDOWN = re.compile(r'data-countdown="(\d+)" data-countdown-kind="(\w+)"')


def test_a_page_limit_shows_a_countdown_and_ends_the_session(make_client, tmp_path, query):
    client = make_client(protocol=_protocol(tmp_path, "limits", LIMITS))
    code = _code_of(_enter(client, "/study", "tl1"))
    page = client.get(f"/p/{code}", follow_redirects=True)
    seconds, kind = COUNTDOWN.search(page.text).groups()
    assert kind == "page" and 290 <= int(seconds) <= 300  # 5 min on the instructions
    assert "When it runs out, your session ends" in page.text
    assert "/js/countdown.js" in page.text
    query(
        "update study_participants set updated_at = datetime('now', '-6 minutes') "
        f"where code = '{code}'"
    )
    ended = client.post(f"/p/{code}/1/instructions", data={}, follow_redirects=True)
    assert 'data-outcome="timed_out"' in ended.text  # the submission came too late
    assert query(
        f"select status, outcome, position from study_participants where code = '{code}'"
    ) == [("dropped", "timed_out", 1)]
    assert query(
        "select reason from study_transitions t join study_participants p on p.id = t.participant_id "
        f"where p.code = '{code}' order by t.id desc limit 1"
    ) == [("timed out: instructions page limit 5 min",)]


def test_the_session_limit_is_the_sooner_one_and_the_sweep_enforces_it(
    make_client, tmp_path, query
):
    client = make_client(protocol=_protocol(tmp_path, "session", LIMITS))
    code = _code_of(_enter(client, "/study", "tl2"))
    other = _code_of(_enter(client, "/study", "tl3"))
    # entered 28 minutes ago, on the instructions since 1 minute: 2 minutes of the session left
    query(
        "update study_participants set created_at = datetime('now', '-28 minutes'), "
        f"updated_at = datetime('now', '-1 minutes') where code = '{code}'"
    )
    page = client.get(f"/p/{code}", follow_redirects=True)
    seconds, kind = COUNTDOWN.search(page.text).groups()
    assert kind == "session" and 100 <= int(seconds) <= 120
    assert "Time left for the whole study" in page.text
    query(
        "update study_participants set created_at = datetime('now', '-31 minutes') "
        f"where code = '{code}'"
    )
    service = client.app.state.studies.default
    assert client.portal.call(service.time_out_idle) == [code]  # the other has time left
    assert query(f"select status from study_participants where code = '{other}'") == [("active",)]
    assert query(
        "select reason from study_transitions t join study_participants p on p.id = t.participant_id "
        f"where p.code = '{code}' order by t.id desc limit 1"
    ) == [("timed out: session limit 30 min",)]


def test_no_limits_no_countdown(make_client, tmp_path):
    client = make_client(protocol=_protocol(tmp_path, "nolimit"))
    code = _code_of(_enter(client, "/study", "tl4"))
    page = client.get(f"/p/{code}", follow_redirects=True)
    assert "data-countdown" not in page.text and "countdown.js" not in page.text
