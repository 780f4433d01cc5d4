"""Per-client-address limits: one address is turned away with a page naming when to retry;
others, and returning participants, are not."""

from __future__ import annotations

import json
import time

import pytest
from starlette.websockets import WebSocketDisconnect

from tests.admission import AGREE
from tests.live.conftest import recv_until, send_input
from tests.security.conftest import client


def _agree(c, query_string: str = ""):
    """Agreeing on the study link's consent page (this creates the participant)."""
    return c.post(f"/study{query_string}", data=AGREE, follow_redirects=False)


def test_study_entries_are_limited_per_address_not_for_everyone(make_app, query):
    app = make_app(limits={"study_entries": "3/hour"})
    greedy = client(app, "10.0.0.1")
    for i in range(3):
        assert _agree(greedy, f"?PROLIFIC_PID=p{i}").status_code == 303
    refused = _agree(greedy, "?PROLIFIC_PID=p9")
    assert refused.status_code == 429
    retry = int(refused.headers["Retry-After"])
    assert 3000 < retry <= 3600
    assert "Please try again in 60 minutes" in refused.text and "3 per hour" in refused.text
    assert query("select count(*) from study_participants") == [(3,)]  # nothing was made
    # another address is not locked out
    assert _agree(client(app, "10.0.0.2")).status_code == 303
    # the limited address's returning participant (their cookie) always gets back in
    again = greedy.get("/study?PROLIFIC_PID=p2", follow_redirects=False)
    assert again.status_code == 303 and again.headers["location"].startswith("/p/")


def test_demo_trials_are_limited_per_address(make_app, query):
    app = make_app(limits={"demo_trials": "2/minute"})
    one = client(app, "10.0.0.1")
    assert [one.get("/play", follow_redirects=False).status_code for _ in range(3)] == [
        303, 303, 429,
    ]  # fmt: skip
    assert client(app, "10.0.0.3").get("/play", follow_redirects=False).status_code == 303
    assert query("select count(*) from trials") == [(3,)]


def test_connect_close_cycles_of_one_trial_are_bounded(make_app, query):
    app = make_app(limits={"trial_connects": "3/minute"})
    c = client(app)
    token = c.get("/play", follow_redirects=False).headers["location"].rsplit("/", 1)[1]
    for _ in range(3):
        with c.websocket_connect(f"/ws/trial/{token}") as ws:
            recv_until(ws, lambda m: m["type"] == "state")
    (trial_id,) = query("select id from trials where token = :t", t=token)[0]

    def transitions():
        return query("select count(*) from trial_transitions where trial_id = :i", i=trial_id)

    # the last disconnect's transition is logged by the writer after the socket closed: wait
    # until the count has settled (unchanged for half a second)
    before, settled = transitions(), time.monotonic()
    while time.monotonic() - settled < 0.5:
        time.sleep(0.05)
        if (now := transitions()) != before:
            before, settled = now, time.monotonic()
    with c.websocket_connect(f"/ws/trial/{token}") as ws:
        error = json.loads(ws.receive_text())
        assert error["code"] == "rate_limited" and "retry in" in error["message"]
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_text()
        assert closed.value.code == 4429
    assert query("select count(*) from trial_transitions where trial_id = :i", i=trial_id) == before


def test_a_message_flood_is_dropped_and_the_trial_goes_on(make_app, query):
    app = make_app(limits={"messages": "5/second"})
    c = client(app)
    token = c.get("/play", follow_redirects=False).headers["location"].rsplit("/", 1)[1]
    with c.websocket_connect(f"/ws/trial/{token}") as ws:
        tick = recv_until(ws, lambda m: m["type"] == "state")[-1]["tick"]
        for seq in range(1, 41):
            send_input(ws, seq, {"kind": "inquire", "robot": "R1"})
        answered = []
        seen = recv_until(ws, lambda m: m["type"] in ("ack", "error") and (
            answered.append(m) or len(answered) == 40))  # fmt: skip
        errors = [m for m in answered if m["type"] == "error"]
        assert len(errors) >= 20 and all(m["code"] == "rate_limited" for m in errors)
        assert errors[0]["message"].startswith("too many messages (at most 5 per second)")
        acks = [m["seq"] for m in answered if m["type"] == "ack"]
        assert len(acks) >= 5 and len(acks) + len(errors) == 40
        assert all(m["tick"] > tick for m in seen if m["type"] == "ack")
    (trial_id,) = query("select id from trials where token = :t", t=token)[0]
    assert query("select count(*) from trial_inputs where trial_id = :i", i=trial_id) == [
        (len(acks),)
    ]


def test_inputs_per_trial_are_bounded(make_app, query):
    app = make_app(live={"max_inputs_per_trial": 3})
    c = client(app)
    token = c.get("/play", follow_redirects=False).headers["location"].rsplit("/", 1)[1]
    with c.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, lambda m: m["type"] == "state")
        for seq in range(1, 4):
            send_input(ws, seq, {"kind": "inquire", "robot": "R1"})
            recv_until(ws, lambda m, s=seq: m["type"] == "ack" and m["seq"] == s)
        send_input(ws, 4, {"kind": "inquire", "robot": "R1"})
        error = recv_until(ws, lambda m: m["type"] == "error")[-1]
        assert error["code"] == "rate_limited" and error["seq"] == 4
    (trial_id,) = query("select id from trials where token = :t", t=token)[0]
    assert query("select count(*) from trial_inputs where trial_id = :i", i=trial_id) == [(3,)]


def test_a_declared_body_over_the_limit_is_refused_before_it_is_read(make_app):
    app = make_app(limits={"max_body_bytes": 4096})
    c = client(app)
    r = c.post("/p/whoever12/0/consent", content=b"a=" + b"x" * 10_000,
               headers={"content-type": "application/x-www-form-urlencoded"})  # fmt: skip
    assert r.status_code == 413 and "4096 bytes" in r.text
    r = c.post("/api/metrics/reset", content=b"x" * 10_000)
    assert r.status_code == 413 and r.json()["detail"].startswith("What was sent")


def test_a_known_prolific_id_is_not_a_login(make_app, query):
    app = make_app()
    first = client(app, "10.0.0.1")
    r = _agree(first, "?PROLIFIC_PID=alice&STUDY_ID=s&SESSION_ID=x")
    own = r.headers["location"]
    code = own.split("/")[2]
    # someone else who knows the id, in another browser: a page saying how to continue
    other = client(app, "10.0.0.9")
    r = other.get("/study?PROLIFIC_PID=alice&STUDY_ID=s&SESSION_ID=x", follow_redirects=False)
    assert r.status_code == 403 and "location" not in r.headers
    assert "browser you started in" in r.text and "contact" in r.text
    assert code not in r.text and "sartrust_resume" not in r.headers.get("set-cookie", "")
    (pid,) = query("select id from study_participants where code = :c", c=code)[0]
    assert query(
        "select reason from study_transitions where participant_id = :i and reason like 'return%'",
        i=pid,
    ) == [("return refused: no resume cookie",)]
    # the participant's own browser, and their own link, lead back to their page
    assert first.get("/study?PROLIFIC_PID=alice", follow_redirects=False).headers["location"] == own
    assert _agree(other, "?PROLIFIC_PID=alice").status_code == 403  # the consent form alike
    assert other.get(f"/p/{code}", follow_redirects=False).headers["location"] == own
