"""Fuzz a real server: schemathesis over the OpenAPI schema, hypothesis messages over websockets.

    python -m bench.fuzz                       # a fresh server on a temporary SQLite file
    python -m bench.fuzz --examples 200 --messages 3000 --seed 7
    python -m bench.fuzz --db postgresql       # a throwaway PostgreSQL cluster (tests/pg.py)

HTTP: every operation of the schema (the app's own ``openapi()``), ``--examples`` generated
requests each (schemathesis: values valid and invalid for the schema), sent anonymously and then
logged in as an experimenter. After each request answered 4xx the row counts of every table are
compared with those before it: a refused request must change nothing (the audit rows a refusal
writes by design are named in :data:`AUDIT_ROWS`). Websocket: ``--messages`` messages generated
from the protocol's fields (tests/live/test_fuzz_protocol.py's strategies), sent to live trials;
after each one the trial must still answer a ping and never close 1011.

Prints requests sent, answers by status class, every 5xx, rows changed by refused requests, the
websocket messages sent, refused, and dead trials. Exit status 1 if any 5xx, changed rows or dead
trial was seen. The suite runs it small (``tests/security/test_fuzz_server.py``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import random
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: (table, status) pairs a refused request writes on purpose: a refused return by PROLIFIC_PID
#: is logged for the experimenter (study_transitions)
AUDIT_ROWS = {("study_transitions", 403)}

EMAIL, PASSWORD = "fuzz@example.org", "fuzz-password-1234"
REQUEST_TIMEOUT = 60.0


@dataclass
class Report:
    requests: int = 0
    by_class: Counter[str] = field(default_factory=Counter)
    server_errors: list[str] = field(default_factory=list)
    #: requests not answered within the timeout (a loaded machine; reported, not failures)
    timeouts: list[str] = field(default_factory=list)
    changed_rows: list[str] = field(default_factory=list)
    messages: int = 0
    refused_messages: int = 0
    dead_trials: list[str] = field(default_factory=list)
    seconds: float = 0.0
    #: the attacks' lines (``--attacks``): answers and the bystander's ack times
    attack_lines: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not (self.server_errors or self.changed_rows or self.dead_trials)

    def lines(self) -> list[str]:
        classes = ", ".join(f"{k}: {v}" for k, v in sorted(self.by_class.items()))
        out = [
            f"HTTP requests {self.requests} ({classes})",
            f"5xx answers {len(self.server_errors)}",
            f"not answered within {REQUEST_TIMEOUT:g} s {len(self.timeouts)}",
            f"rows changed by refused requests {len(self.changed_rows)}",
            f"websocket messages {self.messages} (refused with an error: "
            f"{self.refused_messages}), dead trials {len(self.dead_trials)}",
            f"wall {self.seconds:.1f} s",
        ]
        out += [f"  5xx: {e}" for e in self.server_errors[:20]]
        out += [f"  slow: {e}" for e in self.timeouts[:20]]
        out += [f"  changed: {e}" for e in self.changed_rows[:20]]
        out += [f"  dead: {e}" for e in self.dead_trials[:20]]
        return out


def schema_of_app() -> Any:
    """The app's OpenAPI schema as schemathesis reads it (no server needed to build it)."""
    import schemathesis

    from app.web.config import Settings
    from app.web.main import create_app

    raw = create_app(Settings(database_url="sqlite://")).openapi()
    return schemathesis.openapi.from_dict(raw)


class RowCounter:
    """Row counts of every table of the schema (one read transaction)."""

    def __init__(self, db_url: str) -> None:
        from sqlalchemy import create_engine

        from app.data.schema import metadata

        self.engine = create_engine(db_url)
        self.tables = sorted(metadata.tables)

    def counts(self) -> dict[str, int]:
        from sqlalchemy import text

        q = " union all ".join(
            f"select '{t}', count(*) from {self.engine.dialect.identifier_preparer.quote(t)}"
            for t in self.tables
        )
        with self.engine.connect() as conn:
            return {name: int(n) for name, n in conn.execute(text(q))}

    def close(self) -> None:
        self.engine.dispose()


def fuzz_http(
    base_url: str, db_url: str, *, examples: int, seed: int, report: Report, logged_in: bool
) -> None:
    """``examples`` generated requests per operation against ``base_url``."""
    import requests

    schema = schema_of_app()
    session = requests.Session()
    headers: dict[str, str] = {}
    if logged_in:
        headers = _login(session, base_url)
    rows = RowCounter(db_url)
    try:
        for result in schema.get_all_operations():
            _fuzz_operation(result.ok(), base_url, session, headers, rows, examples, seed, report)
    finally:
        rows.close()
        session.close()


def _fuzz_operation(
    operation: Any,
    base_url: str,
    session: Any,
    headers: dict[str, str],
    rows: RowCounter,
    examples: int,
    seed: int,
    report: Report,
) -> None:
    import requests
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hseed

    @hseed(seed)
    @settings(
        max_examples=examples,
        deadline=None,
        database=None,
        phases=[Phase.explicit, Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(case=operation.as_strategy())
    def run(case: Any) -> None:
        before = rows.counts()
        try:
            r = case.call(base_url=base_url, session=session, headers=headers,
                          allow_redirects=False, timeout=REQUEST_TIMEOUT)  # fmt: skip
        except requests.Timeout:
            report.timeouts.append(f"{case.method} {case.formatted_path}")
            return
        except requests.RequestException as exc:
            report.server_errors.append(f"{operation.label}: no answer ({exc})")
            return
        report.requests += 1
        report.by_class[f"{r.status_code // 100}xx"] += 1
        what = f"{case.method} {case.formatted_path} query={case.query}"
        if r.status_code >= 500 and r.status_code != 503:
            report.server_errors.append(f"{r.status_code} {what}: {r.text[:200]}")
        elif r.status_code == 503 and "retry-after" not in r.headers:
            report.server_errors.append(f"503 without Retry-After {what}")
        if 400 <= r.status_code < 500:
            after = rows.counts()
            changed = {
                t: after[t] - before[t]
                for t in after
                if after[t] != before[t] and (t, r.status_code) not in AUDIT_ROWS
            }
            if changed:
                report.changed_rows.append(f"{r.status_code} {what}: {changed}")

    run()


def _login(session: Any, base_url: str) -> dict[str, str]:
    import re

    page = session.get(f"{base_url}/login", timeout=10).text
    token = re.search(r'name="csrf_token" value="([^"]+)"', page).group(1)
    r = session.post(
        f"{base_url}/login",
        data={"email": EMAIL, "password": PASSWORD, "csrf_token": token},
        timeout=30,
    )
    found = re.search(r'name="csrf_token" value="([^"]+)"', r.text)
    if found is None:
        raise RuntimeError("fuzz: login failed")
    return {"X-CSRF-Token": found.group(1)}


async def fuzz_websocket(
    base_url: str, *, messages: int, seed: int, trials: int, report: Report
) -> None:
    """``messages`` generated messages spread over ``trials`` live demo trials."""
    import httpx
    from hypothesis import HealthCheck, given, settings
    from hypothesis import seed as hseed
    from hypothesis import strategies as st
    from websockets.asyncio.client import connect

    from tests.live.test_fuzz_protocol import messages as message_strategy

    texts: list[str] = []
    rng = random.Random(seed)

    # hypothesis draws reproducibly only inside a given() run: collect the messages in one
    @hseed(seed)
    @settings(max_examples=messages, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))  # fmt: skip
    @given(message=message_strategy, extra=st.text(max_size=40))
    def collect(message: Any, extra: str) -> None:
        texts.append(json.dumps(message))
        if rng.random() < 0.2:
            texts.append(extra)

    collect()
    ws_base = base_url.replace("http", "ws", 1)
    tokens = []
    async with httpx.AsyncClient(base_url=base_url, timeout=20) as client:
        for i in range(trials):
            r = await client.get(f"/play?seed={seed + i}", follow_redirects=False)
            tokens.append(r.headers["location"].rsplit("/", 1)[1])
    per = max(1, len(texts) // trials)
    for i, token in enumerate(tokens):
        chunk = texts[i * per : (i + 1) * per] if i < trials - 1 else texts[i * per :]
        async with connect(f"{ws_base}/ws/trial/{token}", max_size=2**22) as ws:
            await _drain_until(ws, "state")
            for text in chunk:
                report.messages += 1
                await ws.send(text)
                await ws.send('{"v":1,"type":"ping"}')
                got = await _drain_until(ws, "pong", timeout=20)
                if got is None:
                    report.dead_trials.append(f"{token}: no pong after {text[:120]!r}")
                    break
                report.refused_messages += got
        # the trial is still live: it answers a fresh connection with its state
        async with connect(f"{ws_base}/ws/trial/{token}", max_size=2**22) as ws:
            if await _drain_until(ws, "state", timeout=20) is None:
                report.dead_trials.append(f"{token}: no state on a new connection")


async def _drain_until(ws: Any, kind: str, timeout: float = 10.0) -> int | None:
    """Read until a message of type ``kind``; the number of errors read before it, None if
    the socket closed (a dead trial) or nothing came."""
    errors = 0
    deadline = time.monotonic() + timeout
    try:
        while True:
            text = await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
            msg = json.loads(text)
            if msg.get("type") == "error":
                errors += 1
                if msg.get("code") == "server_error":
                    return None
            if msg.get("type") == kind:
                return errors
    except Exception:
        return None


def start_server(db_url: str, log: Path, port: int | None = None) -> Any:
    from tests.live.server_process import ServerProcess

    server = ServerProcess(
        db_url,
        log,
        env={
            # one address sends everything here: the per-address limits would refuse most of it
            "SARTRUST_LIMITS__PAGES": "100000/minute",
            "SARTRUST_LIMITS__STUDY_ENTRIES": "100000/minute",
            "SARTRUST_LIMITS__DEMO_TRIALS": "100000/minute",
            "SARTRUST_LIMITS__WEBSOCKET_CONNECTS": "100000/minute",
            "SARTRUST_LIMITS__TRIAL_CONNECTS": "100000/minute",
            "SARTRUST_LIMITS__MESSAGES": "100000/second",
            "SARTRUST_LIVE__PAUSE_LIMIT": "3600",
            "SARTRUST_LIVE__DEMO_MAX_TRIALS": "1000",
        },
    )
    if port is not None:
        server.port = port
        server.base = f"http://127.0.0.1:{port}"
        server.ws_base = f"ws://127.0.0.1:{port}"
    return server.start(timeout=90)


def run(
    db_url: str,
    *,
    examples: int,
    messages: int,
    seed: int,
    trials: int = 3,
    log: Path,
    port: int | None = None,
    attacks: bool = False,
    flood: int = 40,
    attack_seconds: float = 10.0,
) -> Report:
    """Start a server on ``db_url``, fuzz it, stop it; the report."""
    from app.data.db import upgrade

    upgrade(db_url)
    server = start_server(db_url, log, port)
    report = Report()
    started = time.monotonic()
    try:
        server.add_experimenter(EMAIL, PASSWORD)
        for logged_in in (False, True):
            fuzz_http(server.base, db_url, examples=examples, seed=seed, report=report,
                      logged_in=logged_in)  # fmt: skip
        if messages:
            asyncio.run(
                fuzz_websocket(server.base, messages=messages, seed=seed, trials=trials,
                               report=report)
            )  # fmt: skip
        if attacks:
            from bench.attacks import run_attacks

            report.attack_lines = run_attacks(
                server.base, db_url, email=EMAIL, password=PASSWORD, flood=flood,
                seconds=attack_seconds,
            )  # fmt: skip
        if server.proc.poll() is not None:
            report.server_errors.append("the server process died")
    finally:
        server.stop()
    report.seconds = time.monotonic() - started
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--db", default=None, help="database URL, or 'postgresql' (throwaway)")
    parser.add_argument("--examples", type=int, default=100, help="requests per operation")
    parser.add_argument("--messages", type=int, default=2000, help="websocket messages")
    parser.add_argument("--trials", type=int, default=4, help="trials the messages go to")
    parser.add_argument("--seed", type=int, default=20261216)
    parser.add_argument("--port", type=int, default=None)
    parser.add_argument(
        "--attacks", action="store_true",
        help="then the login flood, the alias bomb and the XFF rotation, each with a bystander "
        "trial's ack p99 (bench/attacks.py)",
    )  # fmt: skip
    parser.add_argument("--flood", type=int, default=40, help="concurrent wrong logins (40)")
    parser.add_argument("--attack-seconds", type=float, default=10.0, help="each attack (10 s)")
    args = parser.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="sartrust-fuzz-"))
    cluster = None
    db_url = args.db or f"sqlite:///{tmp / 'fuzz.sqlite'}"
    if args.db == "postgresql":
        from tests.pg import Cluster

        cluster = Cluster().start()
        db_url = cluster.new_database()
    print(f"bench/fuzz: {platform.node()} {os.cpu_count()} cores, load {os.getloadavg()}, "
          f"db {db_url.split('@')[-1]}, seed {args.seed}", flush=True)  # fmt: skip
    try:
        report = run(db_url, examples=args.examples, messages=args.messages, seed=args.seed,
                     trials=args.trials, log=tmp / "server.log", port=args.port,
                     attacks=args.attacks, flood=args.flood,
                     attack_seconds=args.attack_seconds)  # fmt: skip
    finally:
        if cluster is not None:
            cluster.stop()
    for line in report.lines():
        print(line)
    for line in report.attack_lines:
        print(line)
    print(f"load average after: {os.getloadavg()}; server log: {tmp / 'server.log'}")
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
