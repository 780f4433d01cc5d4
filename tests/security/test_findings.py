"""Findings of the hardening review not covered elsewhere, each a test that failed before its fix.

- a body without ``Content-Length`` was read whole before the size check: two 256 MB posts took
  a server from 110 to 853 MB (real server process; its memory is measured);
- admission ran before the returning-id lookup: with new entries at their global bound, a
  returning participant got the "try again" page too;
- 200 fake practice pages from one client filled the study's games for everyone.

(The other findings' tests: docs/security.md, "Findings and their tests".)
"""

from __future__ import annotations

import httpx
import psutil
import pytest

from tests.admission import AGREE
from tests.live.server_process import ServerProcess
from tests.security.conftest import client

pytestmark = pytest.mark.slow

MB = 1024 * 1024


def test_a_streamed_body_is_cut_off_at_the_limit_without_being_buffered(tmp_path):
    server = ServerProcess(f"sqlite:///{tmp_path / 'body.sqlite'}", tmp_path / "server.log")
    server.start(timeout=60)
    try:
        process = psutil.Process(server.proc.pid)
        before = process.memory_info().rss

        def body():  # no Content-Length: chunked, 256 MiB if the server read it all
            chunk = b"a=" + b"x" * (MB - 2)
            for _ in range(256):
                yield chunk

        # the consent form reads its body; an unknown participant's page is refused unread
        for path, status in (("/study", 413), ("/study", 413), ("/p/whoever12/1/x", 404)):
            try:
                r = httpx.post(
                    server.base + path,
                    content=body(),
                    timeout=60,
                    headers={"content-type": "application/x-www-form-urlencoded"},
                )
                assert r.status_code == status, r.status_code  # fmt: skip
            except (httpx.WriteError, httpx.RemoteProtocolError, httpx.ReadError):
                pass  # the server answered 413 and closed while the client still sent
            grown = process.memory_info().rss - before
            assert grown < 64 * MB, f"the server grew by {grown / MB:.0f} MB"
        assert server.get("/api/health")["ok"] is True
    finally:
        server.stop()


def test_a_returning_participant_gets_in_when_new_entries_are_at_their_bound(
    make_app, query, tmp_path
):
    protocol = tmp_path / "p.yaml"
    protocol.write_text("name: bounded\nlimits: {max_entries_per_minute: 2}\n")
    app = make_app(protocol=str(protocol))
    people = [client(app, f"10.0.1.{i}") for i in range(3)]
    agree = lambda c, pid: c.post(  # noqa: E731
        f"/study?PROLIFIC_PID={pid}", data=AGREE, follow_redirects=False
    )
    assert agree(people[0], "ret0").status_code == 303
    assert agree(people[1], "ret1").status_code == 303
    full = agree(people[2], "new2")
    assert full.status_code == 503 and full.headers["retry-after"]  # the bound of everyone
    # a participant already in comes back (their browser's cookie), bound or not
    back = people[0].get("/study?PROLIFIC_PID=ret0", follow_redirects=False)
    assert back.status_code == 303 and back.headers["location"].startswith("/p/")
    again = agree(people[1], "ret1")  # a double submit of the consent form alike
    assert again.status_code == 303 and again.headers["location"].startswith("/p/")
    assert query("select count(*) from study_participants") == [(2,)]


def test_one_address_cannot_fill_the_study_games(make_app, query, tmp_path):
    protocol = tmp_path / "p.yaml"
    protocol.write_text("name: capped\nlimits: {max_live_trials: 3}\n")
    app = make_app(protocol=str(protocol), limits={"study_entries": "2/hour"})
    greedy = client(app, "10.0.2.1")
    games = 0
    for i in range(6):  # fake participants, each opening the practice game and leaving
        r = greedy.post(f"/study?PROLIFIC_PID=g{i}", data=AGREE)
        if r.status_code != 200 or 'data-page-kind="instructions"' not in r.text:
            assert r.status_code == 429
            continue
        action = r.url.path
        page = greedy.post(action, data={}, follow_redirects=True)
        games += 'data-trial-token="' in page.text
    assert games == 2  # its entries ran out first
    # someone else still gets a practice game
    other = client(app, "10.0.2.2")
    r = other.post("/study?PROLIFIC_PID=o1", data=AGREE)
    page = other.post(r.url.path, data={}, follow_redirects=True)
    assert 'data-trial-token="' in page.text, page.text[:300]
    assert query("select count(*) from trials where kind = 'practice'") == [(3,)]
