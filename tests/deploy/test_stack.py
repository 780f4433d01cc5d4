"""The production stack of ``deploy/``, started here without systemd: PostgreSQL, two workers
from ``deploy/systemd/sartrust@.service``, Caddy from Debian's ``caddy.service`` with the
drop-in and ``deploy/Caddyfile`` (its internal CA for the certificate). Bots complete a study
over https and wss; a worker SIGKILLed mid-trial loses no acknowledged input; the backup unit
writes a backup of the live database."""

from __future__ import annotations

import asyncio
import os
import secrets
import signal
import ssl
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from app.live.client import TrialClient
from tests.deploy.units import Unit, load
from tests.live.conftest import rows
from tests.live.server_process import REPO, free_port, notify_socket, wait_ready
from tests.live.test_shard import expire_once_asked

pytestmark = [pytest.mark.slow, pytest.mark.postgresql, pytest.mark.timeout(1500)]

CADDY = Path("/usr/bin/caddy")
CADDY_UNIT = Path("/lib/systemd/system/caddy.service")
SYSTEMD = REPO / "deploy" / "systemd"

SHORT = """\
name: stack
practice: {min_trials: 1, max_trials: 2}
main: {trials_per_condition: 1}
game: {time_limit: 60.0, explosion_time_min: 36.0, explosion_time_max: 54.0}
"""

INPUTS = [
    {"kind": "inquire", "robot": "R1"},
    {"kind": "instruct", "robot": "R2", "building": 2},
    {"kind": "inquire", "robot": "R2"},
    {"kind": "instruct", "robot": "R1", "building": 4},
]


def base_env() -> dict[str, str]:
    """What systemd gives a service before its own settings: no SARTRUST_*, no PYTHONPATH."""
    keep = ("PATH", "LANG", "LC_ALL", "TZ")
    return {k: os.environ[k] for k in keep if k in os.environ} | {"HOME": "/nonexistent"}


class Started:
    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, unit: Unit, log: Path, env: dict[str, str] | None = None) -> subprocess.Popen:
        full = {**base_env(), **unit.environment, **(env or {})}
        for pre in unit.exec_start_pre:
            subprocess.run(pre, env=full, cwd=unit.working_directory, check=True,
                           capture_output=True, timeout=300)  # fmt: skip
        with notify_socket() as (address, sock), open(log, "ab") as out:
            proc = subprocess.Popen(
                unit.exec_start, env={**full, "NOTIFY_SOCKET": address},
                cwd=unit.working_directory, stdout=out, stderr=out,
                process_group=0,  # as a unit's cgroup: a signal to the group reaches children
            )  # fmt: skip
            self.procs.append(proc)
            assert unit.type == "notify"
            wait_ready(sock, proc, 180, log)
        return proc

    def stop(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10)


@pytest.fixture
def stack(tmp_path, pg_cluster):
    if not CADDY.exists() or not CADDY_UNIT.exists():
        pytest.skip("Debian's caddy package is not installed (scripts/setup.sh --with-proxy)")
    database = pg_cluster.new_database()
    state, backups = tmp_path / "state", tmp_path / "backups"
    state.mkdir()
    backups.mkdir()
    (tmp_path / "short.yaml").write_text(SHORT)
    https_port, http_port = free_port(), free_port()
    site = f"https://localhost:{https_port}"
    workers = [free_port(), free_port()]
    # /etc/sartrust/env: the secrets and settings of the workers (and the test's fast games)
    (tmp_path / "env").write_text(
        f"SARTRUST_ENVIRONMENT=production\nSARTRUST_DATABASE_URL={database}\n"
        f"SARTRUST_SECRET_KEY={secrets.token_urlsafe(48)}\nSARTRUST_PUBLIC_URL={site}\n"
        f"SARTRUST_PROTOCOL={tmp_path / 'short.yaml'}\nSARTRUST_LIVE__TIME_SCALE=20\n"
        # leases no stall of a busy machine outlasts: the test ends the killed worker's itself
        "SARTRUST_HOSTING__LEASE_SECONDS=60\nSARTRUST_HOSTING__RENEW_SECONDS=0.5\n"
        "SARTRUST_HOSTING__FENCE_MARGIN=1\n"
    )
    (tmp_path / "caddy.env").write_text(
        f"SARTRUST_SITE=localhost:{https_port}\n"
        f"SARTRUST_WORKERS={' '.join(f'127.0.0.1:{p}' for p in workers)}\n"
        f"SARTRUST_CADDY_OPTIONS={tmp_path / 'caddy-options'}\n"
    )
    # Caddy's own CA instead of Let's Encrypt, other ports, its files in the test's folder
    (tmp_path / "caddy-options").write_text(
        f"local_certs\nskip_install_trust\nadmin off\nhttp_port {http_port}\n"
        f"https_port {https_port}\nstorage file_system {tmp_path / 'caddy'}\n"
    )
    mapping = {
        "/opt/sartrust/venv/bin/": f"{REPO}/.venv/bin/",
        "/etc/sartrust/env": str(tmp_path / "env"),
        "/etc/sartrust/caddy.env": str(tmp_path / "caddy.env"),
        "/etc/caddy/Caddyfile": str(REPO / "deploy" / "Caddyfile"),
        "/var/lib/sartrust": str(state),
        "/srv/backups": str(backups),
    }
    started = Started()
    try:
        procs = {}
        for port in workers:
            unit = load([SYSTEMD / "sartrust@.service"], instance=str(port), mapping=mapping)
            procs[port] = started.start(unit, tmp_path / f"worker-{port}.log")
        caddy = load([CADDY_UNIT, SYSTEMD / "caddy.service.d" / "sartrust.conf"], mapping=mapping)
        started.start(caddy, tmp_path / "caddy.log")
        root = tmp_path / "caddy" / "pki" / "authorities" / "local" / "root.crt"
        deadline = time.monotonic() + 60
        while True:  # the certificate is issued just after Caddy starts
            try:
                with httpx.Client(verify=ssl.create_default_context(cafile=root)) as http:
                    if http.get(f"{site}/api/health/ready", timeout=10).status_code == 200:
                        break
            except (OSError, httpx.HTTPError):
                pass
            if time.monotonic() > deadline:
                raise TimeoutError((tmp_path / "caddy.log").read_text()[-3000:])
            time.sleep(0.3)
        yield {
            "site": site, "root": root, "database": database, "workers": procs,
            "mapping": mapping, "backups": backups, "tmp": tmp_path,
        }  # fmt: skip
    finally:
        started.stop()


def test_bots_complete_a_study_over_tls_and_a_killed_worker_loses_no_acknowledged_input(
    stack, monkeypatch
):
    site, root, database = stack["site"], stack["root"], stack["database"]
    monkeypatch.setenv("SSL_CERT_FILE", str(root))  # wss:// and https:// trust Caddy's CA
    tls = ssl.create_default_context(cafile=root)
    with httpx.Client(base_url=site, verify=tls, timeout=30) as http:
        page = http.get("/study")
        assert page.status_code == 200 and page.url.scheme == "https"
        # the workers believe Caddy's X-Forwarded-Proto: the login cookie is Secure; the pages
        # name their socket by its path, which the page's own https:// makes wss://
        login = http.get("/login")
        assert "; secure" in login.headers.get("set-cookie", "").lower()
        play = http.get("/play?seed=2", follow_redirects=True)
        assert 'data-ws-url="/ws/trial/' in play.text, play.text[:3000]

    bots = subprocess.run(
        [sys.executable, "-m", "app.cli", "bots", "2", "--server", site, "--seed", "1",
         "--practice-trials", "1"],
        capture_output=True, text=True, timeout=900, cwd=REPO,
        env={**os.environ, "SSL_CERT_FILE": str(root)},
    )  # fmt: skip
    assert bots.returncode == 0, bots.stderr[-3000:]
    import json

    summaries = json.loads(bots.stdout)
    assert [s["status"] for s in summaries] == ["completed", "completed"]
    hosts = {r[0] for r in rows(database, "select worker from trial_leases")} | {
        r[0] for r in rows(database, "select name from live_workers")
    }
    assert len(hosts) >= 2  # both workers served

    # a demo trial over wss; its host is SIGKILLed with inputs acknowledged and one in flight
    with httpx.Client(base_url=site, verify=tls, timeout=30) as http:
        r = http.get("/play?seed=5", follow_redirects=False)
        assert r.status_code == 303
        token = r.headers["location"].rsplit("/", 1)[1]

    async def play() -> tuple[list[dict], str]:
        client = await TrialClient.connect(
            f"wss://localhost:{site.rsplit(':', 1)[1]}/ws/trial/{token}"
        )
        try:
            acks = [await client.act(inp, timeout=20) for inp in INPUTS[:2]]
            (trial_id,) = rows(database, "select id from trials where token = :t", t=token)[0]
            (host,) = rows(
                database, "select worker from trial_leases where trial_id = :i", i=trial_id
            )[0]
            port = int(host.rsplit(":", 1)[1])
            os.killpg(stack["workers"][port].pid, signal.SIGKILL)  # the worker and its writer
            stack["workers"][port].wait(10)
            await client.send_input(INPUTS[2])  # unacknowledged: resent after the reconnect
            await client.wait_for(lambda c: c.closed.is_set(), timeout=30)
            back = asyncio.ensure_future(client.reconnect_until_back(timeout=180))
            # the survivor asks the dead worker for the trial, its heartbeat still valid; the
            # test then ends that heartbeat, as its lease running out would
            await expire_once_asked(database, host, token)
            await back
            acks.append(await client.wait_ack(3, timeout=30))
            acks.append(await client.act(INPUTS[3], timeout=20))
            return acks, host
        finally:
            await client.close()

    acks, killed = asyncio.run(play())
    (trial_id,) = rows(database, "select id from trials where token = :t", t=token)[0]
    logged = rows(database, "select seq, tick from trial_inputs where trial_id = :i", i=trial_id)
    assert len(logged) == len({seq for seq, _ in logged})  # nothing applied twice
    for ack in acks:  # every acknowledged input, at the tick its ack named
        assert dict(logged)[ack["seq"]] == ack["tick"]
    assert [a["seq"] for a in acks] == [1, 2, 3, 4]
    (now_host,) = rows(database, "select worker from trial_leases where trial_id = :i", i=trial_id)[
        0
    ]
    assert now_host != killed  # the survivor took the trial over

    # the backup unit, run as its timer would, against the live database
    backup = load([SYSTEMD / "sartrust-backup.service"], mapping=stack["mapping"])
    env = {**base_env(), **backup.environment}
    subprocess.run(backup.exec_start, env=env, check=True, capture_output=True, timeout=300)
    for post in backup.exec_start_post:
        subprocess.run(post, env=env, check=True, capture_output=True, timeout=60)
    made = list(stack["backups"].glob("study-*.backup"))
    assert len(made) == 1 and made[0].read_bytes()[:5] == b"PGDMP"
