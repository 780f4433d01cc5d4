"""The study flow with two workers on one PostgreSQL database (shared hosting).

Two whole apps (each its own event loop, writer process and locks) on one database stand for two
worker processes; requests reach them at once from threads. What one process guaranteed with
asyncio locks must hold across both: one counterbalancing draw at a time, the entry rate and the
live-trial cap counted over both, one trial per trial page however many tabs, and a withdrawal on
one worker stopping the trial the other hosts.
"""

from __future__ import annotations

import contextlib
import json
import logging
import time
from concurrent.futures import ThreadPoolExecutor, wait

import pytest
from sqlalchemy import create_engine, text
from starlette.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.data.models import LIVE_STATUSES
from app.live.hosting.leases import HostingSettings
from app.live.settings import LiveSettings
from app.study.flow import Flow, PageKind, condition_orders
from app.web.config import Settings
from app.web.main import create_app
from tests.admission import AGREE

pytestmark = [pytest.mark.postgresql, pytest.mark.slow]

LIVE = {str(s) for s in LIVE_STATUSES}

PROTOCOL = (
    "name: shard-{tag}\nlimits: {{max_live_trials: {live}, max_entries_per_minute: {entries}}}\n"
)


@pytest.fixture
def workers(pg_cluster, tmp_path):
    """``workers(live=, entries=)``: two started apps on one new database, and a SQL
    runner. Their leases are far longer than a busy machine stalls a worker: no test here is
    about a lease running out, and with a short one a worker starved of CPU for
    ``lease_seconds - fence_margin`` fences itself (its sockets close with 1012)."""
    db = pg_cluster.new_database()
    engine = create_engine(db)
    clients: list[TestClient] = []

    def start(*, live: int = 50, entries: int = 100) -> tuple[TestClient, TestClient]:
        path = tmp_path / "protocol.yaml"
        path.write_text(PROTOCOL.format(tag=tmp_path.name[-12:], live=live, entries=entries))
        for name in ("a", "b"):
            settings = Settings(
                database_url=db,
                secret_key="a shared secret of the two workers, long enough",
                protocol=path,
                live=LiveSettings(time_scale=10.0),
                hosting=HostingSettings(
                    mode="shared", worker_name=name, lease_seconds=60, renew_seconds=0.25,
                    fence_margin=1, sweep_seconds=1,
                ),
            )  # fmt: skip
            client = TestClient(create_app(settings))
            client.__enter__()
            client.sql = sql
            # build the routes once, in one thread: FastAPI builds them on first match, and
            # doing that in two threads at once races on the warnings filters
            client.get("/study")
            client.post("/study", data={})  # refused without consent: stores nothing
            client.get("/p/not-a-participant-code")
            clients.append(client)
        return clients[0], clients[1]

    def sql(query: str, **params) -> list[tuple]:
        with engine.begin() as conn:
            result = conn.execute(text(query), params)
            return [tuple(r) for r in result] if result.returns_rows else []

    start.sql = sql
    start.db = db
    yield start
    for client in reversed(clients):
        client.__exit__(None, None, None)
    engine.dispose()


def consent(client: TestClient):
    return client.post("/study", data=AGREE, follow_redirects=False)


def at_once(calls):
    """Run the calls together from threads; their results in order."""
    with ThreadPoolExecutor(len(calls)) as pool:
        return [f.result() for f in [pool.submit(c) for c in calls]]


def code_of(response) -> str:
    assert response.status_code == 303, response.text[:300]
    return response.headers["location"].split("/")[2]


def sql_update(sql, code: str, position: int) -> None:
    sql("update study_participants set position = :p where code = :c", p=position, c=code)


def protocol_of(client: TestClient):
    return client.app.state.studies.default.protocol


def first_trial_page(client: TestClient, code: str) -> int:
    """Put the participant on their first main-phase trial page (as if they had got there)."""
    sql = client.sql
    ((order,),) = sql("select condition_order from study_participants where code = :c", c=code)
    order = order if isinstance(order, list) else json.loads(order)
    pages = Flow(protocol_of(client), tuple(order)).pages
    first = next(i for i, p in enumerate(pages) if p.kind is PageKind.TRIAL)
    sql_update(sql, code, first)
    return first


def settled(sql, trial_ids: list[int], within: float = 120.0) -> dict[int, tuple[str, str]]:
    """Each trial's (status, reason) once none of them is live any more (polled: the host's
    writer commits on its own schedule; ``within`` bounds only a failing test)."""
    deadline = time.monotonic() + within
    while True:
        rows = sql(
            "select id, status, status_reason from trials where id = any(:ids)", ids=trial_ids
        )
        found = {r[0]: (r[1], r[2]) for r in rows}
        if all(v[0] not in LIVE for v in found.values()) or time.monotonic() > deadline:
            return found
        time.sleep(0.05)


def test_the_entry_rate_is_counted_over_every_worker(workers):
    a, b = workers(entries=3)
    answers = at_once([lambda c=c: consent(c) for c in (a, b) * 4])
    statuses = sorted(r.status_code for r in answers)
    assert statuses == [303] * 3 + [503] * 5, statuses
    assert workers.sql("select count(*) from study_participants") == [(3,)]


def test_counterbalancing_draws_one_at_a_time_over_every_worker(workers):
    a, b = workers()
    n_orders = len(condition_orders(protocol_of(a)))
    n = 4 * n_orders
    answers = at_once([lambda c=c: consent(c) for c in (a, b) * (n // 2)])
    assert all(r.status_code == 303 for r in answers)
    counts = dict(
        workers.sql("select order_row, count(*) from study_participants group by order_row")
    )
    assert sorted(counts) == list(range(n_orders))
    assert max(counts.values()) - min(counts.values()) <= 1, counts  # as balanced as one process


def test_one_trial_per_trial_page_however_many_tabs_on_whichever_workers(workers):
    a, b = workers()
    code = code_of(consent(a))
    first_trial_page(a, code)
    pages = at_once([lambda c=c: c.get(f"/p/{code}", follow_redirects=True) for c in (a, b) * 3])
    assert all(r.status_code == 200 and "data-trial-token" in r.text for r in pages), [
        r.status_code for r in pages
    ]
    assert workers.sql(
        "select count(*) from study_trials st join study_participants p on p.id = st.participant_id"
        " where p.code = :c", c=code,
    ) == [(1,)]  # fmt: skip
    assert workers.sql("select count(*) from trials") == [(1,)]


def test_the_live_trial_cap_is_counted_over_every_worker(workers):
    a, b = workers(live=1)
    codes = [code_of(consent(a)), code_of(consent(b))]
    for code in codes:
        first_trial_page(a, code)
    pages = at_once(
        [lambda: a.get(f"/p/{codes[0]}", follow_redirects=True),
         lambda: b.get(f"/p/{codes[1]}", follow_redirects=True)]
    )  # fmt: skip
    assert sorted(r.status_code for r in pages) == [200, 503], [r.status_code for r in pages]
    assert workers.sql("select count(*) from trials") == [(1,)]


def test_withdrawing_on_one_worker_stops_the_trial_another_hosts(workers):
    a, b = workers()
    code = code_of(consent(a))
    first_trial_page(a, code)
    assert a.get(f"/p/{code}", follow_redirects=True).status_code == 200
    ((token, trial_id),) = workers.sql("select token, id from trials")
    with b.websocket_connect(f"/ws/trial/{token}") as ws:  # b hosts it now
        assert json.loads(ws.receive_text())["type"] == "state"
        assert workers.sql("select worker from trial_leases") == [("b",)]
        bye = a.post(f"/p/{code}/withdraw", data={"confirm": "yes"})
        assert bye.status_code == 200 and "You have withdrawn" in bye.text
        deadline = time.monotonic() + 60  # the host stops it at its next heartbeat
        with pytest.raises(WebSocketDisconnect) as closed:
            while time.monotonic() < deadline:
                ws.receive_text()
        assert closed.value.code == 4410
    # the host's writer commits the transition just after the close
    assert settled(workers.sql, [trial_id]) == {trial_id: ("invalid", "participant withdrew")}


def test_ending_a_trial_on_one_workers_console_stops_it_on_the_host(workers):
    from tests.console.conftest import add_account, login, session_csrf

    a, b = workers()
    code = code_of(consent(a))
    first_trial_page(a, code)
    assert a.get(f"/p/{code}", follow_redirects=True).status_code == 200
    ((token, trial_id),) = workers.sql("select token, id from trials")
    add_account(workers.db)
    assert login(a).status_code == 303
    with b.websocket_connect(f"/ws/trial/{token}") as ws:  # b hosts it
        assert json.loads(ws.receive_text())["type"] == "state"
        ended = a.post(
            f"/console/trials/{token}/end",
            data={"reason": "stuck", "csrf_token": session_csrf(a)},
            follow_redirects=False,
        )
        assert ended.status_code == 303, ended.text[:300]
        seen = []
        deadline = time.monotonic() + 60  # the host stops it at its next heartbeat
        with pytest.raises(WebSocketDisconnect) as closed:
            while time.monotonic() < deadline:
                seen.append(json.loads(ws.receive_text()))
        assert closed.value.code == 4410
        assert any(m.get("code") == "trial_closed" for m in seen)
    # the host's writer commits the transition just after the close (the trial may never have
    # left ``pending``: the test's participant never sends ``ready``)
    assert settled(workers.sql, [trial_id]) == {
        trial_id: ("invalid", "ended by experimenter lead@lab.example: stuck")
    }
    # a trial that is over cannot be ended again
    again = a.post(
        f"/console/trials/{token}/end", data={"reason": "x", "csrf_token": session_csrf(a)}
    )
    assert again.status_code == 409


def test_console_actions_on_trials_the_other_worker_hosts_take_turns_with_its_commits(
    workers, caplog
):
    """Both workers host ticking trials (their writers commit every few ticks) while each one's
    console ends and excludes, and its participants withdraw from, trials the OTHER one hosts,
    all at once. Every action must reach the host and every commit must go through: a
    transaction that touched a lease before its trial (or the reverse) deadlocks here."""
    from tests.console.conftest import add_account, login, session_csrf

    a, b = workers()
    add_account(workers.db)
    assert login(a).status_code == 303 and login(b).status_code == 303
    csrf = {id(a): session_csrf(a), id(b): session_csrf(b)}
    n = 12
    entries = []  # (worker whose pages and console it uses, host, code)
    for i in range(n):
        front, host = (a, b) if i % 2 == 0 else (b, a)
        code = code_of(consent(front))
        first_trial_page(front, code)
        assert front.get(f"/p/{code}", follow_redirects=True).status_code == 200
        entries.append((front, host, code))
    rows = workers.sql(
        "select p.code, t.token, t.id from study_trials st join trials t on t.id = st.trial_id"
        " join study_participants p on p.id = st.participant_id"
    )
    trial_of = {code: (token, trial_id) for code, token, trial_id in rows}
    assert len(trial_of) == n

    closes: dict[str, int | None] = {}

    def follow(ws, code: str) -> None:
        try:
            while True:
                ws.receive_text()
        except WebSocketDisconnect as exc:
            closes[code] = exc.code

    def act(i: int, front, code: str):
        token = trial_of[code][0]
        kind = i // 2 % 3
        if kind == 0:
            return front.post(
                f"/console/trials/{token}/end",
                data={"reason": "stuck", "csrf_token": csrf[id(front)]},
                follow_redirects=False,
            )
        if kind == 1:
            return front.post(
                f"/console/participants/{code}/exclude",
                data={"reason": "bots", "csrf_token": csrf[id(front)]},
                follow_redirects=False,
            )
        return front.post(f"/p/{code}/withdraw", data={"confirm": "yes"})

    readers = ThreadPoolExecutor(n)
    with readers, contextlib.ExitStack() as stack:  # the sockets close, then the readers end
        sockets = []
        for _front, host, code in entries:
            ws = stack.enter_context(host.websocket_connect(f"/ws/trial/{trial_of[code][0]}"))
            assert json.loads(ws.receive_text())["type"] == "state"
            sockets.append((ws, code))
        hosts = dict(workers.sql("select t.token, l.worker from trial_leases l"
                                 " join trials t on t.id = l.trial_id"))  # fmt: skip
        assert hosts == {
            trial_of[code][0]: ("b" if host is b else "a") for _f, host, code in entries
        }
        following = [readers.submit(follow, ws, code) for ws, code in sockets]
        answers = at_once(
            [lambda i=i, f=f, c=c: act(i, f, c) for i, (f, _h, c) in enumerate(entries)]
        )
        assert [r.status_code for r in answers] == [303, 303, 303, 303, 200, 200] * 2, [
            (r.status_code, r.text[:200]) for r in answers
        ]
        wait(following, timeout=120)  # each host stops its trials at its next heartbeat
    assert closes == {code: 4410 for _f, _h, code in entries}
    ids = [trial_of[code][1] for _f, _h, code in entries]
    found = settled(workers.sql, ids)
    reasons = ["ended by experimenter", "participant excluded by", "participant withdrew"]
    for i, (_f, _h, code) in enumerate(entries):
        status, reason = found[trial_of[code][1]]
        assert status == "invalid" and reason.startswith(reasons[i // 2 % 3]), (code, found)
    failed = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert failed == []
