"""Prometheus metrics, parsed with prometheus_client's own text parser: behind a token on the
server's port, or on an address of their own; JSON logs."""

from __future__ import annotations

import asyncio
import json
import logging
import urllib.error
import urllib.request

import httpx
import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from app.live.client import TrialClient
from app.live.settings import LiveSettings
from app.web.config import Settings
from app.web.main import create_app
from tests.admission import AGREE
from tests.live.server_process import ServerProcess, free_port

TOKEN = "metrics-token-0123456789"
INPUTS = [
    {"kind": "inquire", "robot": "R1"},
    {"kind": "instruct", "robot": "R2", "building": 2},
    {"kind": "inquire", "robot": "R2"},
]


def parse(text: str) -> dict[str, dict]:
    """{family name: {(sample name, sorted labels): value}}."""
    out: dict[str, dict] = {}
    for family in text_string_to_metric_families(text):
        out[family.name] = {
            (s.name, tuple(sorted(s.labels.items()))): s.value for s in family.samples
        }
    return out


def scrape(url: str, token: str | None = TOKEN) -> dict[str, dict]:
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    r = httpx.get(url, headers=headers, timeout=30)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/plain; version=0.0.4")
    return parse(r.text)


def check_histogram(samples: dict, name: str) -> float:
    """Buckets are cumulative and end at +Inf == _count; returns the count."""
    buckets = sorted(
        (float(dict(labels)["le"]), v)
        for (n, labels), v in samples.items()
        if n == f"{name}_bucket"
    )
    counts = [v for _, v in buckets]
    assert buckets[-1][0] == float("inf") and counts == sorted(counts)
    count = samples[(f"{name}_count", ())]
    assert counts[-1] == count
    return count


@pytest.mark.slow
def test_the_metrics_count_what_the_server_did(tmp_path, database):
    server = ServerProcess(
        database, tmp_path / "server.log", "--time-scale", "5",
        env={"SARTRUST_PROMETHEUS__TOKEN": TOKEN},
    ).start()  # fmt: skip
    try:
        with httpx.Client(base_url=server.base, timeout=30) as http:
            # a participant of the default study
            r = http.post("/study", data=AGREE, follow_redirects=True)
            assert "/p/" in str(r.url)
        assert httpx.get(server.base + "/metrics", timeout=30).status_code == 401
        wrong = httpx.get(
            server.base + "/metrics", headers={"Authorization": "Bearer nope"}, timeout=30
        )
        assert wrong.status_code == 401
        token = server.new_trial(seed=4)

        async def play() -> tuple[list[dict], dict]:
            client = await TrialClient.connect(f"{server.ws_base}/ws/trial/{token}")
            try:
                acks = [await client.act(inp, timeout=20) for inp in INPUTS]
                await client.wait_for(lambda c: c.tick > acks[-1]["tick"] + 2, timeout=20)
                # scraped while the trial runs and its socket is open
                found = await asyncio.to_thread(scrape, server.base + "/metrics")
                return acks, found
            finally:
                await client.close()

        acks, m = asyncio.run(play())
    finally:
        server.stop()
    assert all(a["accepted"] for a in acks)
    info = m["sartrust_info"]
    ((_, labels),) = info
    assert dict(labels)["hosting"] == "single" and dict(labels)["version"]
    # one trial ran: every room-tick it stepped, its three acks, commits of its rows
    assert m["sartrust_ticks"][("sartrust_ticks_total", ())] >= acks[-1]["tick"]
    assert check_histogram(m["sartrust_ack_latency_seconds"], "sartrust_ack_latency_seconds") == 3
    # every room-tick is either on time (its lateness measured) or run early for an input
    ticks = m["sartrust_ticks"][("sartrust_ticks_total", ())]
    early = m["sartrust_early_ticks"][("sartrust_early_ticks_total", ())]
    lateness = check_histogram(
        m["sartrust_tick_lateness_seconds"], "sartrust_tick_lateness_seconds"
    )
    assert lateness + early == ticks
    assert check_histogram(m["sartrust_commit_seconds"], "sartrust_commit_seconds") >= 1
    assert m["sartrust_commit_rows"][("sartrust_commit_rows_total", ())] >= len(INPUTS)
    live = m["sartrust_live_trials"]
    assert live[("sartrust_live_trials", (("status", "running"),))] == 1, live
    people = m["sartrust_participants"]
    assert sum(people.values()) == 1
    ((_, labels),) = people
    assert dict(labels)["status"] == "active"
    assert "sartrust_errors" in m and "process_cpu_seconds" in m


def test_metrics_on_an_address_of_their_own(migrated_sqlite_url):
    port = free_port()
    settings = Settings(
        database_url=migrated_sqlite_url,
        prometheus={"listen": f"127.0.0.1:{port}"},
        live=LiveSettings(writer="thread"),
    )
    with TestClient(create_app(settings)) as client:
        assert client.get("/metrics").status_code == 404  # not on the server's own port
        logging.getLogger("app.test").error("something went wrong")
        m = parse(
            urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=10).read().decode()
        )
        errors = m["sartrust_errors"]
        assert errors[("sartrust_errors_total", (("logger", "app.test"),))] == 1
        assert m["sartrust_live_trials"][("sartrust_live_trials", (("status", "running"),))] == 0
    with pytest.raises(urllib.error.URLError):  # stopped with the server
        urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5)


def test_metrics_are_off_unless_configured(migrated_sqlite_url):
    settings = Settings(database_url=migrated_sqlite_url, live=LiveSettings(writer="thread"))
    with TestClient(create_app(settings)) as client:
        assert client.get("/metrics").status_code == 404


@pytest.mark.parametrize(
    ("key", "value"), [("token", "short"), ("listen", "9464"), ("listen", "host:99999")]
)
def test_bad_metrics_settings_are_refused(key, value):
    with pytest.raises(ValueError):
        Settings(prometheus={key: value})


@pytest.mark.slow
def test_json_logs(tmp_path, database):
    server = ServerProcess(
        database, tmp_path / "server.log", "--log-format", "json", "--log-level", "info"
    ).start()
    try:
        assert httpx.get(server.base + "/api/health", timeout=30).status_code == 200
    finally:
        server.stop()
    lines = [line for line in (tmp_path / "server.log").read_text().splitlines() if line.strip()]
    records = [json.loads(line) for line in lines if line.startswith("{")]
    assert any(r["message"] == "Application startup complete." for r in records)
    assert any(r["logger"] == "uvicorn.access" and "/api/health" in r["message"] for r in records)
    for r in records:
        assert {"time", "level", "logger", "message"} <= set(r)
    # every other line is the one-time setup link the server prints (not a log record)
    assert all(line.startswith("{") or "setup" in line or "account" in line for line in lines)
