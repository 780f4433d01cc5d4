"""The withdraw link: on every study page; a confirmation, then flagged withdrawn (data kept or
deleted as the protocol says), a goodbye page, and no way back into the study."""

from __future__ import annotations

import pytest

from tests.admission import AGREE

from .conftest import add_account

PROTOCOL = (
    "name: wd-{mode}\nmain: {{trials_per_condition: 1}}\npractice: {{min_trials: 1, max_trials: 2}}\n"
    "withdrawal: {{data: {mode}}}\n"
)


@pytest.mark.parametrize("mode", ["keep", "delete"])
def test_withdraw_keeps_or_deletes_as_the_protocol_says(make_client, db_url, tmp_path, query, mode):
    add_account(db_url)
    protocol = tmp_path / "wd.yaml"
    protocol.write_text(PROTOCOL.format(mode=mode))
    client = make_client(protocol=protocol)
    moved = client.post(
        "/study?PROLIFIC_PID=w1&STUDY_ID=s&SESSION_ID=x",
        data=AGREE,
        follow_redirects=False,
    )
    assert moved.status_code == 303, moved.text
    url = moved.headers["location"]
    code = url.split("/")[2]
    assert query("select count(*) from survey_answers") == [(1,)]  # the consent
    assert f'href="/p/{code}/withdraw"' in client.get(url).text

    confirm = client.get(f"/p/{code}/withdraw")
    assert confirm.status_code == 200 and "data-withdraw-confirm" in confirm.text
    assert ("deleted" in confirm.text) == (mode == "delete")
    assert query("select status from study_participants") == [("active",)]  # not yet
    bye = client.post(f"/p/{code}/withdraw", data={"confirm": "yes"})
    assert bye.status_code == 200 and "You have withdrawn" in bye.text
    status, pid = query("select status, prolific_pid from study_participants")[0]
    assert status == "withdrawn"
    answers = query("select count(*) from survey_answers")[0][0]
    if mode == "keep":
        assert answers == 1 and pid == "w1"
    else:
        assert answers == 0 and pid is None
    # no way back in: every page of theirs is the goodbye page, and nothing is saved
    assert "You have withdrawn" in client.get(f"/p/{code}").text
    assert "You have withdrawn" in client.get(url).text
    client.post(url, data={"x": "1"})
    assert query("select count(*) from survey_answers")[0][0] == answers
    assert query("select status from study_participants") == [("withdrawn",)]
