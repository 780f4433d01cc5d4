"""A practice game that was never connected expires and does not count toward the practice
minimum: the page gets a fresh game with the same seed (real server, pause limit 2 s)."""

from __future__ import annotations

import asyncio
import re
import time

import pytest

from app.bots.participant import BotParticipant
from tests.bots.conftest import start_server, stop_server
from tests.bots.test_pages import enter, state

pytestmark = pytest.mark.slow


@pytest.fixture
def quick_expiry_server(tmp_path, monkeypatch):
    monkeypatch.setenv("SARTRUST_LIVE__PAUSE_LIMIT", "2")
    server = start_server(tmp_path, name="expiry")  # practice minimum 1
    yield server
    stop_server(server)


def trial_row(server, token):
    (row,) = server.sql(
        "select id, status, status_reason, seed, replaced_by_id from trials where token = ?", token
    )
    return row


def token_of(page: str) -> str:
    return re.search(r'data-trial-token="([^"]+)"', page).group(1)


def test_an_unplayed_practice_game_expires_without_counting(quick_expiry_server):
    server = quick_expiry_server
    client, code, url = enter(server)
    page = client.post(url, data={}, follow_redirects=True).text  # the instructions
    first = token_of(page)  # the practice game's page is open; its socket never connects
    # the sweeper expires it; nothing is sent anywhere (no socket ever opened): read the row
    deadline = time.monotonic() + 30
    while trial_row(server, first)[1] != "invalid":
        assert time.monotonic() < deadline, "the unconnected practice game did not expire"
        time.sleep(0.3)
    _, _, reason, seed, _ = trial_row(server, first)
    assert reason == "never connected within the pause limit"

    # back on the page: a fresh game (same seed) to play, not the practice choice
    again = client.get(f"/p/{code}", follow_redirects=True)
    assert 'data-trial-token="' in again.text, again.text[-1500:]
    second = token_of(again.text)
    assert second != first
    second_id, status, _, second_seed, _ = trial_row(server, second)
    assert status == "pending" and second_seed == seed
    assert trial_row(server, first)[4] == second_id  # the expired one points to it
    # and the minimum is not met by the game nobody played
    refused = client.post(f"/p/{code}/2/practice", data={"choice": "done"})
    assert refused.status_code == 409 and "finish the practice trial" in refused.text
    assert state(server, code)[1] == 2

    # the fresh game, played, counts: now the participant may go on
    bot = BotParticipant(server.url, seed=3)
    ws = f"{server.url.replace('http', 'ws')}/ws/trial/{second}"
    asyncio.run(bot._play({"ws-url": ws, "trial-token": second, "study-page": "practice"}))
    # its end was committed before its "ended" message: the page has moved on
    r = client.get(f"/p/{code}", follow_redirects=True)
    assert 'data-page-kind="practice"' in r.text  # the choice: another, or go on
    r = client.post(str(r.url.path), data={"choice": "done"}, follow_redirects=True)
    assert 'data-page-kind="trust_survey"' in r.text
    # the participant's data: one practice trial played, the expired one replaced
    (played,) = server.sql("select value from survey_answers where item = 'practice_trials'")
    assert str(played[0]).strip('"') == "1"
