"""A server killed (SIGKILL) during a trust-preserved game: the participant comes back to the
same game, the trial controller is rebuilt from its stored configuration and replayed, and the
stored trust windows go on without a gap or a change."""

from __future__ import annotations

import asyncio
import json
import re
import signal

import httpx
import pytest

from app.bots.participant import BotParticipant
from app.live.client import resolve_ws_url
from tests.admission import AGREE
from tests.bots.conftest import Server, serve, start_server, stop_server

pytestmark = pytest.mark.slow


def restart(server: Server, tmp_path) -> Server:
    """The same database and protocol, a new process (and port)."""
    server.process.send_signal(signal.SIGKILL)
    server.process.wait()
    server.log.close()
    port = int(server.url.rsplit(":", 1)[1])
    args = ["--protocol", str(server.protocol), "--time-scale", "10", "--restart-policy", "resume"]
    process, log = serve(port, server.database_url, args, tmp_path / "second.log")
    return Server(server.url, server.db, server.protocol, process, log, server.db_url)


def attrs(html: str) -> dict[str, str]:
    return dict(re.findall(r'data-([a-z-]+)="([^"]*)"', html))


async def play_until(ws_url: str, seconds: float) -> None:
    from app.game.scripted_human import ScriptedHuman
    from app.live.client import TrialClient

    client = await TrialClient.connect(ws_url)
    human = ScriptedHuman(3, trust={"R1": 0.2, "R2": 0.6})
    last = -1
    try:
        while client.time < seconds and client.ended is None:
            if client.tick != last and client.status == "running":
                last = client.tick
                for inp in human.decide(client.view):
                    await client.send_input(inp)
            await client.wait_for(lambda c, t=last: c.tick != t or c.ended is not None)
    finally:
        await client.close()


def windows(server: Server, trial_id: int) -> list[tuple]:
    return server.sql(
        'select robot, "window", t_start, t_end, posterior, level, data from trust_windows '
        'where trial_id = ? order by robot, "window"',
        trial_id,
    )


def test_a_killed_server_resumes_the_trust_preserved_game(tmp_path, database):
    server = start_server(tmp_path, name="restart", limit=90.0, time_scale=10.0, db_url=database)
    try:
        with httpx.Client(base_url=server.url, timeout=20.0) as http:
            # a first participant (consenting) takes the baseline-first order
            http.post("/study", data=AGREE)
            r = http.post("/study", data=AGREE, follow_redirects=True)
            code = r.url.path.split("/")[2]
            r = http.post(r.url.path, data={}, follow_redirects=True)  # instructions
            a = attrs(r.text)
            bot = BotParticipant(server.url, seed=4)
            asyncio.run(bot._play({**a, "study-page": "practice"}))
            # the game's end was committed before its "ended" message: the page moved on
            r = http.get(f"/p/{code}", follow_redirects=True)
            assert 'data-page-kind="practice"' in r.text
            r = http.post(r.url.path, data={"choice": "done"}, follow_redirects=True)
            r = http.post(r.url.path, data={"r1": "8", "r2": "5"}, follow_redirects=True)
            assert "Team B" in r.text  # trust-preserved first
            r = http.post(r.url.path, data={}, follow_redirects=True)
            a = attrs(r.text)
            token = a["trial-token"]
            asyncio.run(play_until(resolve_ws_url(a["ws-url"], server.url), 45.0))
        (trial_id,) = server.sql("select id from trials where token = ?", token)[0]
        # every tick the client saw was committed before it was sent (its windows with it)
        before = windows(server, trial_id)
        assert len(before) >= 8  # 4 windows per robot
        (status,) = server.sql("select status from trials where id = ?", trial_id)[0]
        assert status in ("running", "paused")  # killed mid-game
        server = restart(server, tmp_path)
        with httpx.Client(base_url=server.url, timeout=20.0) as http:
            r = http.get(f"/p/{code}", follow_redirects=True)
            a = attrs(r.text)
            assert a["trial-token"] == token  # the same game, resumed
            asyncio.run(BotParticipant(server.url, seed=5)._play({**a, "study-page": "trial"}))
        after = windows(server, trial_id)
        assert set(before) <= set(after)  # what was stored before the kill is unchanged
        for robot in ("R1", "R2"):
            ks = [w[1] for w in after if w[0] == robot]
            assert ks == list(range(1, len(ks) + 1))  # no gap, no repeat
            (end,) = server.sql("select time from outcomes where trial_id = ?", trial_id)[0]
            assert ks[-1] == int(-(-end // 10))  # up to the game's end
            cw = [json.loads(w[6])["condition_window"] for w in after if w[0] == robot]
            assert cw == ks
        (status,) = server.sql("select status from trials where id = ?", trial_id)[0]
        assert status == "ended"
    finally:
        stop_server(server)
