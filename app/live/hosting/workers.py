"""``sartrust serve --workers N``: N worker processes on one machine, one PostgreSQL database.

Each worker is a whole ``sartrust serve --hosting shared`` process on its own port (``PORT``,
``PORT+1``, ...): its own event loop, tick clocks and database writer, so the rooms spread over
the cores. The reverse proxy of ``deploy/`` sends each trial's socket to one worker by its token
and pages to any. This supervisor migrates the database once, starts the workers, starts a worker
again when it dies (it takes its trials back under the same name), and stops them all on SIGTERM
or Ctrl-C; a worker whose supervisor is SIGKILLed gets a SIGTERM from the kernel (Linux).
"""

from __future__ import annotations

import argparse
import functools
import os
import secrets
import signal
import subprocess
import sys
import time
from typing import Any

from app.live.hosting.parent_death import stop_with_parent

#: a worker that dies sooner than this after its start is not started again (a configuration
#: error, not a crash)
MIN_UPTIME = 5.0


def worker_argv(args: argparse.Namespace, settings: Any, port: int) -> list[str]:
    argv = [
        sys.executable, "-m", "app.cli", "serve", "--host", args.host, "--port", str(port),
        "--db", settings.database_url, "--hosting", "shared", "--log-level", args.log_level,
    ]  # fmt: skip
    if args.protocol:
        argv += ["--protocol", str(args.protocol)]
    for flag, value in (
        ("--time-scale", args.time_scale),
        ("--restart-policy", args.restart_policy),
        ("--pause-limit", args.pause_limit),
        ("--forwarded-allow-ips", settings.forwarded_allow_ips),
    ):
        if value is not None:
            argv += [flag, str(value)]
    if args.worker_name:
        argv += ["--worker-name", f"{args.worker_name}-{port}"]
    return argv


def run_workers(args: argparse.Namespace, settings: Any) -> int:
    from app.data.db import upgrade

    if settings.migrate_on_start:
        upgrade(settings.database_url)
    env = dict(os.environ)
    if settings.secret_key is None and "SARTRUST_SECRET_KEY" not in env:
        # development: one key for every worker, so a console login works on all of them
        env["SARTRUST_SECRET_KEY"] = secrets.token_urlsafe(48)
    ports = [args.port + i for i in range(args.workers)]
    procs: dict[int, subprocess.Popen[bytes]] = {}
    started: dict[int, float] = {}

    metrics_at = settings.prometheus.address()

    token_metrics = settings.prometheus.token is not None and metrics_at is None
    near = {"0.0.0.0": "127.0.0.1", "": "127.0.0.1", "::": "[::1]"}.get(args.host, args.host)

    def start(port: int) -> None:
        worker_env = env
        if metrics_at is not None:  # worker k serves its metrics on the given port + k
            host, first = metrics_at
            worker_env = {
                **env,
                "SARTRUST_PROMETHEUS__LISTEN": f"{host}:{first + port - args.port}",
            }
        elif token_metrics:  # /metrics on any worker adds up every worker's
            others = [f"http://{near}:{p}" for p in ports if p != port]
            worker_env = {**env, "SARTRUST_PROMETHEUS__PEERS": ",".join(others)}
        procs[port] = subprocess.Popen(
            worker_argv(args, settings, port),
            env=worker_env,
            # a SIGKILLed supervisor's workers stop too (cleanly: SIGTERM); this process has
            # no other thread, so a preexec_fn is safe here
            preexec_fn=functools.partial(stop_with_parent, os.getpid()),
        )
        started[port] = time.monotonic()

    stopping = False

    def stop(signum: int, frame: Any) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    for port in ports:
        start(port)
    print(
        f"sartrust serve: {args.workers} workers on {args.host} ports {ports[0]}-{ports[-1]} "
        "(one PostgreSQL database); put the proxy in front of them (deploy/haproxy.cfg, "
        "docs/deploy.md)",
        flush=True,
    )
    code = 0
    try:
        while not stopping:
            time.sleep(0.5)
            for port, proc in list(procs.items()):
                status = proc.poll()
                if status is None or stopping:
                    continue
                if time.monotonic() - started[port] < MIN_UPTIME:
                    print(f"sartrust serve: the worker on port {port} exited at once "
                          f"(status {status}); stopping", file=sys.stderr)  # fmt: skip
                    stopping, code = True, 1
                    break
                print(f"sartrust serve: the worker on port {port} died (status {status}); "
                      "starting it again", file=sys.stderr)  # fmt: skip
                start(port)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 30
        for proc in procs.values():
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
    return code


__all__ = ["run_workers", "worker_argv"]
