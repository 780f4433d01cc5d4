"""The participant pages refuse what a participant must not do, and change nothing (real server)."""

from __future__ import annotations

import re

import httpx
import pytest

from tests.admission import AGREE, through_check

pytestmark = pytest.mark.slow


_OPEN: list[httpx.Client] = []


@pytest.fixture(autouse=True)
def _close_clients():
    yield
    while _OPEN:
        _OPEN.pop().close()


def enter(server, **params) -> tuple[httpx.Client, str, str]:
    """A newcomer: the study link's consent page, then agreeing (the participant is created
    with their consent); returns their client, code and current page (the instructions)."""
    client = httpx.Client(base_url=server.url, timeout=20.0)
    _OPEN.append(client)
    r = through_check(client, client.get("/study", params=params, follow_redirects=False))
    assert r.status_code == 200 and 'data-page-kind="consent"' in r.text
    action = re.search(r'<form method="post" action="([^"]+)"', r.text).group(1)
    r = client.post(action.replace("&amp;", "&"), data=AGREE, follow_redirects=False)
    assert r.status_code == 303
    url = r.headers["location"]
    code = url.split("/")[2]
    return client, code, url


def state(server, code):
    (row,) = server.sql(
        "select id, position, status, params from study_participants where code = ?", code
    )
    return row


def answers(server, pid):
    return server.sql("select item, value from survey_answers where participant_id = ?", pid)


def test_entry_stores_the_crowdsourcing_parameters_and_a_returning_pid_resumes(study_server):
    params = {"PROLIFIC_PID": "pp1", "STUDY_ID": "st1", "SESSION_ID": "se1", "x": "y"}
    client, code, url = enter(study_server, **params)
    assert url == f"/p/{code}/1/instructions"
    _, _, _, stored = state(study_server, code)
    assert '"PROLIFIC_PID": "pp1"' in stored and '"x"' not in stored
    again = client.get("/study", params={"PROLIFIC_PID": "pp1"}, follow_redirects=False)
    assert again.headers["location"] == url  # the same participant, not a new one
    bad = client.get("/study", params={"PROLIFIC_PID": "<script>"})
    assert bad.status_code == 400 and "PROLIFIC_PID" in bad.text


def test_pages_cannot_be_reached_out_of_order(study_server):
    client, code, url = enter(study_server)
    pid, position, _, _ = state(study_server, code)
    assert position == 1 and answers(study_server, pid) == [("consent", "yes")]
    for other in (
        f"/p/{code}/3/trust_survey",
        f"/p/{code}/0/consent",
        f"/p/{code}/0/debrief",
        f"/p/{code}/99/x",
        f"/p/{code}/zero/instructions",
        f"/p/{code}/-1/instructions",
    ):
        r = client.get(other, follow_redirects=False)
        assert r.status_code == 303 and r.headers["location"] == url
    # a form for a later page is refused and nothing changes
    r = client.post(f"/p/{code}/3/trust_survey", data={"r1": "5", "r2": "5"})
    assert r.status_code == 409 and "not saved" in r.text and url in r.text
    # the consent page is gone for good
    assert client.post(f"/p/{code}/0/consent", data=AGREE).status_code == 409
    assert state(study_server, code)[1] == position
    assert answers(study_server, pid) == [("consent", "yes")]
    assert client.post(url, data={}, follow_redirects=False).status_code == 303
    assert client.post(url, data={}).status_code == 409


def test_forged_or_foreign_codes_reach_nothing(study_server):
    client, code, url = enter(study_server)
    _, other, _ = enter(study_server)
    for forged in ("A" * 22, "nope", code[:-1] + ("x" if code[-1] != "x" else "y")):
        r = client.get(f"/p/{forged}")
        assert r.status_code == 404 and "no such participant" in r.text
        r = client.post(f"/p/{forged}/1/instructions", data={})
        assert r.status_code == 404
    # a participant's own code never moves another participant
    client.post(url, data={})
    assert state(study_server, other)[1] == 1
    assert client.get("/api/study/participants/" + "B" * 22).status_code == 404
    # the summary names the conditions: not before the participant has finished
    assert client.get(f"/api/study/participants/{code}").status_code == 403


def walk_to_trust_survey(client, code, url):
    r = client.post(url, data={}, follow_redirects=True)  # the instructions
    # the practice page is a trial: the browser would play it; here we wait for nothing and
    # check that its form (choosing to stop) is refused while the trial is unplayed
    assert 'data-trial-token="' in r.text
    refused = client.post(f"/p/{code}/2/practice", data={"choice": "done"})
    assert refused.status_code == 409 and "finish the practice trial" in refused.text
    return re.search(r'data-trial-token="([^"]+)"', r.text).group(1)


@pytest.mark.parametrize(
    ("form", "words"),
    [
        ({"r1": "11", "r2": "3"}, "outside 0-10"),
        ({"r1": "4"}, "required"),
        ({}, "required"),
        ({"r1": "4.5", "r2": "3"}, "whole number"),
    ],
)
def test_out_of_range_or_missing_answers_are_refused(study_server, form, words):
    import asyncio

    from app.bots.participant import BotParticipant

    # a bot plays the practice trial, then stops on the trust survey page
    bot = BotParticipant(study_server.url, seed=1)
    client, code, url = enter(study_server)
    token = walk_to_trust_survey(client, code, url)
    ws = f"{study_server.url.replace('http', 'ws')}/ws/trial/{token}"
    asyncio.run(bot._play({"ws-url": ws, "trial-token": token, "study-page": "practice"}))
    r = client.get(f"/p/{code}", follow_redirects=True)
    for _ in range(50):
        if "data-page-kind" in r.text:
            break
        r = client.get(f"/p/{code}", follow_redirects=True)
    assert 'data-page-kind="practice"' in r.text  # the choice: another, or go on
    r = client.post(str(r.url.path), data={"choice": "done"}, follow_redirects=True)
    assert 'data-page-kind="trust_survey"' in r.text
    pid, position, _, _ = state(study_server, code)
    before = answers(study_server, pid)
    bad = client.post(str(r.url.path), data=form)
    assert bad.status_code == 422 and words in bad.text and "nothing was saved" in bad.text
    assert state(study_server, code)[1] == position
    assert answers(study_server, pid) == before
    good = client.post(str(r.url.path), data={"r1": "7", "r2": "2"}, follow_redirects=True)
    assert 'data-page-kind="condition"' in good.text
    (grounding,) = study_server.sql("select grounding from study_participants where id = ?", pid)[0]
    assert '"source"' in grounding and '"reason"' in grounding


def test_the_server_refuses_to_start_on_a_bad_protocol(tmp_path):
    import subprocess
    import sys

    from tests.bots.conftest import REPO

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nautonomy:\n  repair:\n    bribery: true\n")
    out = subprocess.run(
        [sys.executable, "-m", "app.cli", "serve", "--protocol", str(bad), "--port", "1",
         "--db", f"sqlite:///{tmp_path / 'x.sqlite'}"],
        cwd=REPO, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert out.returncode != 0
    assert out.stderr.strip().splitlines()[-1] == (
        f"sartrust serve: {bad}:4: autonomy.repair.bribery: unknown setting 'bribery'"
    )
