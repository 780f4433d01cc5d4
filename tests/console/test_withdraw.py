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


def _input(seq: int) -> str:
    import json

    return json.dumps(
        {"v": 1, "type": "input", "seq": seq, "input": {"kind": "inquire", "robot": "R1"}}
    )


def test_withdrawing_during_a_live_game_leaves_none_of_its_logs(
    make_client, db_url, tmp_path, query, caplog
):
    """``data: delete`` while the participant plays (inputs arriving all along): the game is
    stopped before its logs are erased, so no tick of it lands after the erasure, and the
    host logs no error."""
    import json
    import logging
    import threading

    from starlette.websockets import WebSocketDisconnect

    from app.study.flow import Flow, PageKind
    from app.study.withdrawal import TRIAL_LOGS

    add_account(db_url)
    protocol = tmp_path / "wd.yaml"
    protocol.write_text(PROTOCOL.format(mode="delete"))
    client = make_client(protocol=protocol)
    moved = client.post("/study", data=AGREE, follow_redirects=False)
    code = moved.headers["location"].split("/")[2]
    ((order,),) = query("select condition_order from study_participants where code = :c", c=code)
    order = order if isinstance(order, list) else json.loads(order)
    pages = Flow(client.app.state.studies.by_name["wd-delete"].protocol, tuple(order)).pages
    first = next(i for i, p in enumerate(pages) if p.kind is PageKind.TRIAL)
    query("update study_participants set position = :p where code = :c", p=first, c=code)
    assert client.get(f"/p/{code}", follow_redirects=True).status_code == 200
    ((token, trial_id),) = query("select token, id from trials")
    tables = [t.__tablename__ for t in TRIAL_LOGS]
    caplog.set_level(logging.WARNING)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        assert json.loads(ws.receive_text())["type"] == "state"
        acked = 0
        for seq in range(1, 6):  # the game is running and logging
            ws.send_text(_input(seq))
        while acked < 5:
            message = json.loads(ws.receive_text())
            assert message["type"] != "error", message
            acked += message["type"] == "ack"
        assert query("select count(*) from trial_inputs where trial_id = :t", t=trial_id) == [(5,)]
        done = threading.Event()
        bye: list = []

        def withdraw() -> None:
            bye.append(client.post(f"/p/{code}/withdraw", data={"confirm": "yes"}))
            done.set()

        thread = threading.Thread(target=withdraw)
        thread.start()
        seq = 6
        with pytest.raises(WebSocketDisconnect) as closed:  # inputs go on until the close
            while True:
                ws.send_text(_input(seq))
                seq += 1
                ws.receive_text()
        thread.join(120)
    assert done.is_set() and bye[0].status_code == 200 and "You have withdrawn" in bye[0].text
    assert closed.value.code == 4410
    client.portal.call(client.app.state.live.writer.flush)  # whatever the game still had queued
    left = {t: query(f"select count(*) from {t} where trial_id = :t", t=trial_id)[0][0]
            for t in tables}  # fmt: skip
    assert left == dict.fromkeys(tables, 0)
    assert query("select status, status_reason from trials") == [
        ("invalid", "participant withdrew")
    ]
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert not errors, [r.getMessage() for r in errors]
