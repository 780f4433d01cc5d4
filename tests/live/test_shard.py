"""Two workers on one PostgreSQL database behind the shipped HAProxy configuration: one is
killed with SIGKILL mid-trial, and the other resumes its trials with no acknowledged input lost.

The workers' leases are far longer than a busy machine can stall a worker, so no worker fences
itself or loses its trials for being slow (on a loaded machine 3-s leases did). A test that
needs a worker's lease to run out ends it itself, once it has killed or frozen that worker and a
survivor has been seen waiting for it (:func:`expire_once_asked`): the test, not the wall clock,
decides when the lease expires."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import re
import time
import urllib.parse
import urllib.request
from collections import defaultdict
from datetime import datetime

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.orm import Session

from app.data.repositories import trials as trials_repo
from app.live.client import ClientError, TrialClient
from app.study.flow import Flow, PageKind
from app.study.protocol.loader import load_protocol
from tests.admission import AGREE
from tests.live.conftest import replayed_view, rows
from tests.live.server_process import (
    ProxyProcess,
    ServerProcess,
    consecutive_free_ports,
    kill_tree,
)

pytestmark = [pytest.mark.slow, pytest.mark.postgresql]

#: leases no stall of a busy machine outlasts (and the sweeps' grace past an expiry: as long);
#: renewals, sweeps and the handover polls as often as in a short-lease setup
LEASES = {
    "SARTRUST_HOSTING__LEASE_SECONDS": "60",
    "SARTRUST_HOSTING__RENEW_SECONDS": "0.5",
    "SARTRUST_HOSTING__FENCE_MARGIN": "1",
    "SARTRUST_HOSTING__SWEEP_SECONDS": "1",
}
INPUTS = [
    {"kind": "inquire", "robot": "R1"},
    {"kind": "instruct", "robot": "R2", "building": 2},
    {"kind": "inquire", "robot": "R2"},
]


@pytest.fixture
def proxy_or_skip():
    if not ProxyProcess.available():
        if os.environ.get("CI"):
            raise RuntimeError("haproxy is not installed; scripts/setup.sh --with-proxy")
        pytest.skip("haproxy is not installed (scripts/setup.sh --with-proxy)")


def hosts(db_url) -> dict[str, str]:
    """trial token -> the worker holding its lease"""
    return dict(
        rows(
            db_url,
            "select t.token, l.worker from trial_leases l join trials t on t.id = l.trial_id",
        )
    )


def lease_of(db_url: str, token: str) -> tuple[str, str | None] | None:
    """(host, request) of trial ``token``'s lease, None without one."""
    found = rows(
        db_url,
        "select l.worker, l.request from trial_leases l join trials t on t.id = l.trial_id "
        "where t.token = :t",
        t=token,
    )
    return found[0] if found else None


def expire(db_url: str, worker: str, *, past_grace: bool = False) -> datetime:
    """End ``worker``'s heartbeat now, as ``lease_seconds`` without a renewal would (the test
    has killed or frozen it): from then on a worker asked for one of its trials takes it;
    ``past_grace``: as if it had ended an hour ago, so the others' sweeps take the rest too.
    The moment, by the database's clock (a frozen worker holds no lock on its row: its
    heartbeat commits as it runs)."""
    engine = create_engine(db_url)
    try:
        with engine.begin() as conn:
            return conn.execute(
                text(
                    "update live_workers set expires_at = clock_timestamp() - "
                    "make_interval(secs => :ago) where name = :n returning clock_timestamp()"
                ),
                {"ago": 3600 if past_grace else 0, "n": worker},
            ).scalar_one()
    finally:
        engine.dispose()


async def expire_once_asked(db_url: str, worker: str, token: str) -> datetime:
    """Wait until a participant's socket has made another worker ask ``worker`` (killed or
    frozen, its heartbeat still valid) to hand trial ``token`` over, which that worker does
    instead of taking the trial while the heartbeat holds; then :func:`expire` it."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + 90  # bounds only a failing test
    while (found := lease_of(db_url, token)) != (worker, "handover"):
        assert found is not None and found[0] == worker, found  # nobody took it meanwhile
        assert loop.time() < deadline, f"nobody asked {worker} for {token}: {found}"
        await asyncio.sleep(0.1)
    return expire(db_url, worker)


async def reconnect(client: TrialClient, timeout: float = 30.0) -> float:
    """Reconnect through the proxy until a worker serves the trial; the seconds it took."""
    loop = asyncio.get_running_loop()
    start = loop.time()
    while True:
        try:
            await client.reconnect(timeout=15)
            return loop.time() - start
        except (OSError, TimeoutError, ClientError, ConnectionError) as exc:
            if loop.time() - start > timeout:
                raise AssertionError(f"no worker took the trial over: {exc}") from exc
            client.errors.clear()
            await asyncio.sleep(0.2)


@contextlib.contextmanager
def workers_behind_proxy(tmp_path, db_url: str, names: tuple[str, ...] = ("a", "b")):
    """Shared-hosting workers of these names on ``db_url`` (:data:`LEASES`, time scale 5) behind
    the shipped HAProxy configuration: ``(workers by name, proxy)``; all stopped on the way
    out, the proxy first."""
    args = ("--hosting", "shared", "--time-scale", "5")
    workers = {
        name: ServerProcess(db_url, tmp_path / f"{name}.log", *args, "--worker-name", name,
                            env=LEASES)
        for name in names
    }  # fmt: skip
    for worker in workers.values():
        worker.start()
    proxy = ProxyProcess([f"127.0.0.1:{w.port}" for w in workers.values()],
                         tmp_path / "proxy.log")  # fmt: skip
    try:
        proxy.start()
        yield workers, proxy
    finally:
        proxy.stop()
        for worker in reversed(workers.values()):
            worker.stop()


async def open_trials(
    proxy: ProxyProcess, db_url: str, at_least: dict[str, int]
) -> tuple[dict[str, TrialClient], dict[str, list[dict]], dict[str, str]]:
    """Demo trials through the proxy, each played to its first acked input, until every worker
    named in ``at_least`` hosts that many (the hash of the token decides who hosts which): the
    clients, the acks by token and each trial's host."""
    clients: dict[str, TrialClient] = {}
    acked: dict[str, list[dict]] = defaultdict(list)
    for seed in range(40):
        token = proxy.new_trial(seed=seed)
        client = await TrialClient.connect(f"{proxy.ws_base}/ws/trial/{token}")
        clients[token] = client
        acked[token].append(await client.act(INPUTS[0], timeout=15))
        held = hosts(db_url)
        if all(sum(1 for t in clients if held.get(t) == w) >= n for w, n in at_least.items()):
            break
    held = {t: hosts(db_url)[t] for t in clients}
    assert set(held.values()) == set(at_least), held
    return clients, acked, held


def test_sigkill_of_a_worker_hands_its_trials_to_the_other(tmp_path, pg_cluster, proxy_or_skip):
    db_url = pg_cluster.new_database()
    with workers_behind_proxy(tmp_path, db_url) as (workers, proxy):
        a = workers["a"]

        async def scenario():
            clients, acked, held = await open_trials(proxy, db_url, {"a": 2, "b": 2})
            for token, client in clients.items():
                for inp in INPUTS[1:]:
                    acked[token].append(await client.act(inp, timeout=15))
            # one more input each, in flight when the worker dies: acked later or never, but
            # never lost once acked
            in_flight = {
                t: await c.send_input({"kind": "move", "target": 1}) for t, c in clients.items()
            }
            kill_tree(a.proc)
            moved = [t for t in clients if held[t] == "a"]
            stayed = [t for t in clients if held[t] == "b"]
            for token in moved:
                await clients[token].wait_for(lambda c: c.closed.is_set(), timeout=15)
            # the first participant back reaches b while a's heartbeat is still valid: b asks a
            # to hand the trial over and waits, until a's lease runs out (the test ends it)
            back = asyncio.ensure_future(reconnect(clients[moved[0]], timeout=120))
            expired = await expire_once_asked(db_url, "a", moved[0])
            took = {moved[0]: await back}
            for token in moved:
                client = clients[token]
                if token not in took:
                    took[token] = await reconnect(client)
                state = (client.tick, dict(client.view))
                acked[token].append(await client.wait_ack(in_flight[token], timeout=15))
                acked[token].append(
                    await client.act({"kind": "inquire", "robot": "R1"}, timeout=15)
                )
                took[token] = (took[token], state)
            for token in stayed:  # the other worker's trials never stopped
                client = clients[token]
                assert not client.closed.is_set()
                acked[token].append(await client.wait_ack(in_flight[token], timeout=15))
                acked[token].append(
                    await client.act({"kind": "inquire", "robot": "R1"}, timeout=15)
                )
            for client in clients.values():
                await client.close()
            return moved, stayed, acked, took, expired

        moved, stayed, acked, took, expired = asyncio.run(scenario())
    assert moved and stayed
    assert set(hosts(db_url).values()) <= {"b"}  # every lease is the survivor's now
    for token, acks in acked.items():
        ((trial_id, seed),) = rows(db_url, "select id, seed from trials where token = :t", t=token)
        logged = dict(
            rows(
                db_url,
                "select seq, tick from trial_inputs where trial_id = :i and seq is not null",
                i=trial_id,
            )
        )
        for ack in acks:  # every acknowledged input is in the log, at the tick its ack named
            assert logged[ack["seq"]] == ack["tick"], (token, ack)
        keys = rows(
            db_url, "select tick, position from relational_events where trial_id = :i", i=trial_id
        )
        assert len(keys) == len(set(keys))  # nothing logged twice
        seqs = rows(
            db_url,
            "select seq from trial_inputs where trial_id = :i and seq is not null",
            i=trial_id,
        )
        assert len(seqs) == len(set(seqs))
    for token in moved:
        ((trial_id, seed),) = rows(db_url, "select id, seed from trials where token = :t", t=token)
        _, (tick, view) = took[token]
        # the new host serves exactly the committed trial, replayed from the log
        assert view == replayed_view(db_url, trial_id, seed, tick)
        transitions = rows(
            db_url,
            "select from_status, to_status, reason, at from trial_transitions "
            "where trial_id = :i order by id",
            i=trial_id,
        )
        lost = [t for t in transitions if t[:3] == ("running", "paused", "host lost")]
        assert len(lost) == 1, transitions
        assert lost[0][3] >= expired  # nobody took the trial while a's heartbeat held
        assert transitions[-1][1] in ("running", "paused")


def study_trial_page(proxy: ProxyProcess, db_url: str, code: str | None = None) -> tuple[str, str]:
    """A study participant's trial page through the proxy: one who consents now (``code``
    None), put on their first trial page as if they had got there; their code and the trial
    token the page names."""
    if code is None:
        consent = urllib.parse.urlencode(AGREE).encode()
        with urllib.request.urlopen(proxy.base + "/study", data=consent, timeout=15) as r:
            code = urllib.parse.urlsplit(r.geturl()).path.split("/")[2]
        ((order,),) = rows(
            db_url, "select condition_order from study_participants where code = :c", c=code
        )
        pages = Flow(load_protocol(), tuple(json.loads(order))).pages
        first = next(i for i, page in enumerate(pages) if page.kind is PageKind.TRIAL)
        execute(db_url, "update study_participants set position = :p where code = :c",
                p=first, c=code)  # fmt: skip
    with urllib.request.urlopen(f"{proxy.base}/p/{code}", timeout=15) as r:
        page = r.read().decode()
    found = re.search(r'data-trial-token="([^"]+)"', page)
    assert found, page[:500]
    return code, found.group(1)


def execute(db_url: str, sql: str, **params) -> None:
    engine = create_engine(db_url)
    try:
        with engine.begin() as conn:
            conn.execute(text(sql), params)
    finally:
        engine.dispose()


#: the survivors replace a dead worker's running trials (interrupted + a clean new trial)
REPLACE = {**LEASES, "SARTRUST_LIVE__RESTART_POLICY": "replace"}


def test_sigkill_of_a_worker_under_policy_replace_interrupts_and_replaces_its_trials(
    tmp_path, pg_cluster, proxy_or_skip
):
    """Three workers, so that two survivors race for the dead worker's trials (their sweeps,
    and the socket of the page that comes back): each trial is interrupted and replaced once.
    Demo trials and a study participant's trial; the participant's page leads to the
    replacement."""
    db_url = pg_cluster.new_database()
    args = ("--hosting", "shared", "--time-scale", "5")
    workers = {
        name: ServerProcess(db_url, tmp_path / f"{name}.log", *args, "--worker-name", name,
                            env=REPLACE)
        for name in "abc"
    }  # fmt: skip
    for worker in workers.values():
        worker.start()
    proxy = ProxyProcess([f"127.0.0.1:{w.port}" for w in workers.values()], tmp_path / "proxy.log")

    def status(token: str) -> str:
        return rows(db_url, "select status from trials where token = :t", t=token)[0][0]

    async def open_link(token: str) -> tuple[tuple[int, str | None, int, dict], dict]:
        """A page opening a trial's link once a survivor serves it: the state it is sent
        (tick, status, next seq, view) and the ack of one input it then plays."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 60  # bounds only a failing test
        while True:
            try:
                client = await TrialClient.connect(f"{proxy.ws_base}/ws/trial/{token}", timeout=15)
                break
            except (OSError, TimeoutError, ClientError) as exc:
                assert loop.time() < deadline, f"no worker serves {token}: {exc}"
                await asyncio.sleep(0.2)
        state = (client.tick, client.status, client.next_seq, dict(client.view))
        ack = await client.act({"kind": "inquire", "robot": "R1"}, timeout=15)
        await client.close()
        return state, ack

    try:
        proxy.start()

        async def scenario():
            clients, acked, held = await open_trials(proxy, db_url, {"a": 2, "b": 1, "c": 1})
            study: dict[str, str] = {}  # trial token -> its participant's code
            while "a" not in {held[t] for t in study}:  # until the dead worker hosts one
                assert len(study) < 25, held
                code, token = study_trial_page(proxy, db_url)
                clients[token] = await TrialClient.connect(f"{proxy.ws_base}/ws/trial/{token}")
                acked[token].append(await clients[token].act(INPUTS[0], timeout=15))
                held[token], study[token] = hosts(db_url)[token], code
            for token, client in clients.items():
                for inp in INPUTS[1:]:
                    acked[token].append(await client.act(inp, timeout=15))
            in_flight = {
                t: await c.send_input({"kind": "move", "target": 1}) for t, c in clients.items()
            }
            kill_tree(workers["a"].proc)
            moved = [t for t in clients if held[t] == "a"]
            stayed = [t for t in clients if held[t] != "a"]
            for token in moved:  # their pages are gone; what was acked before stays acked
                client = clients[token]
                await client.wait_for(lambda c: c.closed.is_set(), timeout=15)
                if in_flight[token] in client.acks:
                    acked[token].append(client.acks[in_flight[token]])
                await client.close()
            for token in stayed:  # the survivors' own trials never stopped
                acked[token].append(await clients[token].wait_ack(in_flight[token], timeout=15))
            # one participant comes back at once: their socket makes a survivor ask the dead
            # worker for the trial while its heartbeat holds, and take it once it has expired
            # (the test ends it); the others come back after a survivor's sweep has replaced
            # their trial already (the test puts the end of the heartbeat past the sweeps' grace)
            first = next(t for t in moved if t not in study)
            link = asyncio.ensure_future(open_link(first))
            expired = await expire_once_asked(db_url, "a", first)
            answers = {first: await link}
            expire(db_url, "a", past_grace=True)
            routed = {}  # the study trial's token -> the one its participant's page names now
            for token in moved:
                if token == first:
                    continue
                deadline = asyncio.get_running_loop().time() + 30
                while status(token) != "interrupted":
                    assert asyncio.get_running_loop().time() < deadline, status(token)
                    await asyncio.sleep(0.2)
                if token in study:  # the participant's page, reloaded
                    _, routed[token] = study_trial_page(proxy, db_url, study[token])
                    answers[token] = await open_link(routed[token])
                else:  # the demo page, reloaded: its own link
                    answers[token] = await open_link(token)
            for token in stayed:
                client = clients[token]
                acked[token].append(await client.act({"kind": "inquire", "robot": "R1"}, 15))
                assert not client.closed.is_set()
            # while every survivor still runs (a clean stop gives its leases up)
            leases = dict(rows(db_url, "select trial_id, worker from trial_leases"))
            statuses = {t: status(t) for t in clients}
            reasons = {
                t: rows(
                    db_url,
                    "select reason from trial_transitions where trial_id = "
                    "(select id from trials where token = :t) order by id",
                    t=t,
                )
                for t in stayed
            }
            for client in clients.values():
                await client.close()
            return (moved, stayed, acked, held, answers, leases, statuses, reasons, study, routed,
                    expired)  # fmt: skip

        (moved, stayed, acked, held, answers, leases, statuses, reasons, study, routed, expired) = (
            asyncio.run(scenario())
        )
        api = {token: proxy.get(f"/api/trials/{token}") for token in moved}
        # checked while the survivors run: stopped cleanly, one would give its leases up and
        # the other replace its trials in turn (policy replace)
        assert moved and stayed
        for token, acks in acked.items():  # every acknowledged input is logged, once, at its tick
            ((trial_id,),) = rows(db_url, "select id from trials where token = :t", t=token)
            logged = rows(
                db_url, "select seq, tick from trial_inputs where trial_id = :i and seq is not null",
                i=trial_id,
            )  # fmt: skip
            assert len(logged) == len(dict(logged))
            for ack in acks:
                assert dict(logged)[ack["seq"]] == ack["tick"], (token, ack)
            keys = rows(
                db_url,
                "select tick, position from relational_events where trial_id = :i",
                i=trial_id,
            )
            assert len(keys) == len(set(keys))
        for token in stayed:  # untouched: running on the same worker until its page left
            ((trial_id,),) = rows(db_url, "select id from trials where token = :t", t=token)
            assert statuses[token] == "running" and leases[trial_id] == held[token]
            assert reasons[token] == [("created",), ("connected",)]
        engine = create_engine(db_url)
        try:
            with Session(engine) as s:
                latest = {t: trials_repo.latest_trial(s, trials_repo.trial_by_token(s, t)).token
                          for t in moved}  # fmt: skip
        finally:
            engine.dispose()
        for token in moved:
            ((old_id, seed, status_now, why, replaced_by),) = rows(
                db_url,
                "select id, seed, status, status_reason, replaced_by_id from trials where token = :t",
                t=token,
            )
            assert (status_now, why) == ("interrupted", "host lost")
            assert statuses[token] == "interrupted"
            transitions = rows(
                db_url,
                "select from_status, to_status, reason, at from trial_transitions "
                "where trial_id = :i order by id",
                i=old_id,
            )
            *_, (from_status, to_status, reason, at) = transitions
            assert (to_status, reason) == ("interrupted", "host lost (policy replace)")
            assert from_status in ("running", "paused")
            assert [t[1] for t in transitions].count("interrupted") == 1
            assert at >= expired  # nobody took the trial while its host's heartbeat held
            assert old_id not in leases  # the old trial's lease is given up
            # exactly one replacement, linked both ways, with the same seed, that started clean
            ((new_id, new_token, new_seed),) = rows(
                db_url, "select id, token, seed from trials where replaces_id = :i", i=old_id
            )
            assert replaced_by == new_id and new_seed == seed
            columns = "kind, settings, autonomy, repair, session_id, controller, controller_config"
            assert rows(db_url, f"select {columns} from trials where id = :i", i=new_id) == rows(
                db_url, f"select {columns} from trials where id = :i", i=old_id
            )  # the same game, and for the study trial the same condition's controller
            assert latest[token] == new_token  # what the data layer's readers follow
            if token in study:  # the participant's trial page now names the replacement
                assert routed[token] == new_token
            assert api[token]["status"] == "interrupted" and api[token]["replaced_by"] == new_token
            # the old link leads to the replacement: its fresh state, numbered from 1
            (tick, client_status, next_seq, view), ack = answers[token]
            assert client_status == "running" and next_seq == 1
            if token not in study:  # a demo trial: the view of its seed at that tick
                assert view == replayed_view(db_url, new_id, seed, tick)
            assert ack["accepted"] and ack["tick"] > tick
            new_log = rows(db_url, "select seq, tick from trial_inputs where trial_id = :i",
                           i=new_id)  # fmt: skip
            assert new_log == [(1, ack["tick"])]
            assert rows(
                db_url, "select from_status, to_status, reason from trial_transitions "
                "where trial_id = :i order by id limit 1", i=new_id,
            ) == [(None, "pending", f"replaces trial {old_id}")]  # fmt: skip
        assert any(held[t] == "a" for t in study) and routed
        # nothing else was created: one replacement per trial of the dead worker
        assert rows(db_url, "select count(*) from trials") == [(len(acked) + len(moved),)]
    finally:
        proxy.stop()
        for worker in workers.values():
            worker.stop()


def test_a_takeover_under_policy_replace_that_fails_leaves_the_trial_to_a_retry(
    pg_cluster, monkeypatch
):
    """Under policy replace a takeover marks the trial interrupted, writes its replacement and
    gives the lease up in one transaction: when the replacement cannot be written the trial is
    left as it was, running with nobody's lease (no reader finds it interrupted with nowhere to
    lead), an orphan that the next sweep (here: the next call) replaces."""
    from starlette.testclient import TestClient

    from app.data.repositories import hosting as hosting_queries
    from app.live.hosting.leases import HostingSettings
    from app.live.settings import LiveSettings
    from app.web.config import Settings
    from app.web.main import create_app
    from tests.live.conftest import call, new_trial

    db_url = pg_cluster.new_database()
    # no sweep of its own during the test: the takeovers below are the only ones
    hosting = HostingSettings(mode="shared", worker_name="b", lease_seconds=3, renew_seconds=0.5,
                              fence_margin=1, sweep_seconds=3600)  # fmt: skip
    live = LiveSettings(time_scale=10.0, restart_policy="replace")
    refused = True
    insert_trial = trials_repo.insert_trial

    def insert_or_refuse(*args, **kwargs):
        if refused:
            raise RuntimeError("the database refused the replacement")
        return insert_trial(*args, **kwargs)

    def state(trial_id):
        return rows(
            db_url,
            "select t.status, t.replaced_by_id, l.worker from trials t "
            "left join trial_leases l on l.trial_id = t.id where t.id = :i",
            i=trial_id,
        )[0]

    settings = Settings(database_url=db_url, live=live, hosting=hosting)
    with TestClient(create_app(settings)) as client:
        token = new_trial(client, seed=4)
        ((trial_id,),) = rows(db_url, "select id from trials where token = :t", t=token)
        monkeypatch.setattr(trials_repo, "insert_trial", insert_or_refuse)
        # the trial ran on worker "a", whose heartbeat expired an hour ago
        execute(
            db_url,
            "insert into live_workers (name, host, pid, started_at, expires_at) values "
            "('a', 'gone', 1, now() - interval '2 hours', now() - interval '1 hour')",
        )
        execute(
            db_url,
            "update trials set status = 'running', started_at = now(), tick = 40 where id = :i",
            i=trial_id,
        )
        execute(db_url, "insert into trial_leases (trial_id, worker, acquired_at) values "
                "(:i, 'a', now() - interval '2 hours')", i=trial_id)  # fmt: skip
        with pytest.raises(RuntimeError, match="refused the replacement"):
            call(client, client.app.state.live.leases.adopt, trial_id)
        assert state(trial_id) == ("running", None, None)
        assert rows(db_url, "select count(*) from trials") == [(1,)]
        engine = create_engine(db_url)
        try:
            with Session(engine) as s:
                orphans = hosting_queries.orphans(s, pause_limit=3600, grace=3)
        finally:
            engine.dispose()
        assert orphans == [trial_id]  # what a sweep takes over
        refused = False  # the database takes writes again
        call(client, client.app.state.live.leases.adopt, trial_id)
    ((new_id,),) = rows(db_url, "select id from trials where replaces_id = :i", i=trial_id)
    assert state(trial_id) == ("interrupted", new_id, None)
    assert rows(
        db_url, "select from_status, to_status, reason from trial_transitions "
        "where trial_id = :i and to_status = 'interrupted'", i=trial_id,
    ) == [("running", "interrupted", "host lost (policy replace)")]  # fmt: skip


def test_serve_workers_starts_supervises_and_stops_its_workers(tmp_path, pg_cluster):
    import signal
    import subprocess
    import sys
    import urllib.request

    import psutil

    from tests.live.server_process import REPO

    db_url = pg_cluster.new_database()
    port = consecutive_free_ports(2)
    log = open(tmp_path / "workers.log", "wb")  # noqa: SIM115
    parent = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--workers", "2", "--port", str(port),
         "--db", db_url, "--log-level", "warning"],
        cwd=REPO, stdout=log, stderr=log, env={**os.environ, **LEASES},
    )  # fmt: skip

    def ready(p: int) -> bool:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{p}/api/health/ready", timeout=2) as r:
                return r.status == 200
        except OSError:
            return False

    def wait(predicate, timeout=60.0):
        deadline = time.monotonic() + timeout
        while not predicate():
            assert parent.poll() is None, (tmp_path / "workers.log").read_text()[-2000:]
            assert time.monotonic() < deadline, (tmp_path / "workers.log").read_text()[-2000:]
            time.sleep(0.2)

    try:
        wait(lambda: ready(port) and ready(port + 1))
        names = {r[0] for r in rows(db_url, "select name from live_workers")}
        assert len(names) == 2 and all(n.endswith((f":{port}", f":{port + 1}")) for n in names)
        # a worker that dies is started again by the supervisor (after its minimum uptime)
        time.sleep(5)
        (first, *_) = [c for c in psutil.Process(parent.pid).children() if str(port) in c.cmdline()]
        first.kill()
        wait(lambda: not ready(port), timeout=20)
        wait(lambda: ready(port))
        assert {r[0] for r in rows(db_url, "select name from live_workers")} == names
    finally:
        children = psutil.Process(parent.pid).children(recursive=True)
        parent.send_signal(signal.SIGTERM)
        parent.wait(60)
        log.close()
        _, alive = psutil.wait_procs(children, timeout=20)
        for proc in alive:
            proc.kill()
    assert parent.returncode == 0
    assert not alive  # SIGTERM stopped every worker
    assert rows(db_url, "select count(*) from live_workers") == [(0,)]  # they left cleanly
