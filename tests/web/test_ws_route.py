"""The websocket route: a failure in handling a message is a logged server error, not a
silent disconnect."""

from __future__ import annotations

import json
import logging

from tests.live.conftest import new_trial


def test_a_handler_error_is_logged_and_closes_with_1011(client, caplog):
    token = new_trial(client)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        assert json.loads(ws.receive_text())["type"] == "state"
        room = client.app.state.live.room(token)

        def broken(conn, text):
            raise RuntimeError("handler bug")

        room.handle_text = broken
        with caplog.at_level(logging.ERROR, logger="app.web.routes.ws"):
            ws.send_text(json.dumps({"type": "input", "seq": 1, "input": {"kind": "inquire"}}))
            while True:
                message = ws.receive()
                if message["type"] == "websocket.close":
                    break
    assert message["code"] == 1011
    failures = [r for r in caplog.records if r.name == "app.web.routes.ws"]
    assert failures and "websocket handler failed" in failures[0].getMessage()
    assert failures[0].exc_info[1].args == ("handler bug",)
