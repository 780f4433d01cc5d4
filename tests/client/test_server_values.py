"""What the page's scripts take from the server (``data-server``, app/web/client.py) is on
every page, equals the server's own behaviour, and the scripts hold no copy of it."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser

import pytest

from app.data.models import LIVE_STATUSES, TRANSITIONS, TrialStatus
from app.game.types import ABANDONED, COMPLETED, EXPLOSION, OUTCOME_TEXTS, TIME_LIMIT
from app.live.rooms import messages
from app.web.client import server_values, server_values_json
from tests.client.conftest import ROOT
from tests.live.conftest import new_trial
from tests.web.conftest import client, db_url, make_client  # noqa: F401


class _Body(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.server: str | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "body":
            self.server = dict(attrs).get("data-server")


def _page_values(html: str) -> object:
    body = _Body()
    body.feed(html)
    assert body.server is not None, "no data-server on the page's body"
    return json.loads(body.server)


@pytest.mark.parametrize("path", ["/", "/login", "play"])
def test_every_page_carries_the_server_values(client, path):  # noqa: F811
    if path == "play":
        path = f"/play/{new_trial(client)}"
    response = client.get(path)
    assert response.status_code == 200, response.text
    assert _page_values(response.text) == server_values_json()


def test_the_final_close_and_error_codes_are_those_the_server_sends(client):  # noqa: F811
    from starlette.websockets import WebSocketDisconnect

    values = server_values()
    with client.websocket_connect("/ws/trial/forged-token-123456") as ws:
        error = json.loads(ws.receive_text())
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_text()
    assert error["code"] in values.final_error_codes
    assert closed.value.code in values.final_close_codes
    assert error["v"] == values.protocol_version == messages.VERSION


def test_the_statuses_are_the_trial_state_machines():
    values = server_values()
    terminal = {s for s, after in TRANSITIONS.items() if not after}
    assert {values.ended_status, *values.stopped_statuses} == terminal
    assert values.ended_status == TrialStatus.ENDED
    # paused: live, and it can run again
    assert values.paused_status in LIVE_STATUSES
    assert TrialStatus.RUNNING in TRANSITIONS[TrialStatus(values.paused_status)]


def test_every_outcome_and_stopped_status_has_its_text():
    values = server_values()
    engine = (ROOT / "app" / "game" / "engine.py").read_text()
    reasons = set(re.findall(r"self\._finish\(k, (?:True|False), (\w+)\)", engine))
    assert reasons == {"COMPLETED", "EXPLOSION", "TIME_LIMIT", "ABANDONED"}
    assert set(OUTCOME_TEXTS) == {COMPLETED, EXPLOSION, TIME_LIMIT, ABANDONED}
    assert set(values.outcome_texts) == set(OUTCOME_TEXTS) | set(values.stopped_statuses)


def _scripts() -> dict[str, str]:
    return {
        str(p.relative_to(ROOT)): p.read_text()
        for p in (ROOT / "static" / "js").rglob("*.js")
        if p.name != "server.js"
    }


#: literals of server constants that no script may hold (each comes from data-server)
COPIES = [
    r"\b4404\b",
    r"\b4410\b",
    r'"unknown_trial"',
    r'"trial_closed"',
    r'"(?:R1|R2|H)"',
    r'"seek_confirmation"',
    r'"(?:invalid|interrupted)"',
    r'status === "paused"',
    r"PROTOCOL_VERSION = \d",
    r"\b(?:completed|explosion|time_limit|abandoned): ",
    r"\|\| (?:300|100|10)\b",  # the game's time limit, map size, building size, tick rate
]


@pytest.mark.parametrize("pattern", COPIES)
def test_no_script_holds_a_copy_of_a_server_constant(pattern):
    found = [
        f"{path}:{n}: {line.strip()}"
        for path, text in _scripts().items()
        for n, line in enumerate(text.splitlines(), 1)
        if re.search(pattern, line) and not line.lstrip().startswith(("//", "*", "/*"))
    ]
    assert found == []


def test_the_check_finds_a_copy():
    line = 'if (msg.code === "unknown_trial") return;'
    assert any(re.search(p, line) for p in COPIES)
    assert not any(
        re.search(p, "if (SERVER.final_error_codes.includes(msg.code)) return;") for p in COPIES
    )
