"""Load test of several workers on one PostgreSQL database behind the shipped HAProxy config.

Starts everything itself: a throwaway PostgreSQL cluster (Debian's server, ``tests/pg.py``, with
fsync and synchronous commits ON unless ``--pg-fast``), W workers (``sartrust serve --hosting
shared``, default 2: one per core), HAProxy with the configuration ``sartrust proxy-config``
prints (``deploy/haproxy.cfg`` for two local workers), then for each N: a fresh database, N demo
trials created through the proxy, N participants driven through the proxy by the load clients of
``bench/load.py`` (``bench/load_client.py``: Poisson inputs, 0.5/s each), a warm-up, and the
measured seconds. It prints the same figures as ``bench/load.py`` (medians with the min-max range
over ``--repeat`` runs), with what the workers measure combined:

- client round trip (send -> ack, send -> tick): every participant's samples together (exact);
- tick lateness and ack latency: the WORSE of the workers' p50/p99 (each worker measures its
  own rooms; the worse one bounds the whole);
- CPU: the workers summed (% of one core), their writers summed, the clients, and PostgreSQL's
  and HAProxy's processes; how many trials each worker hosted;
- the reference (an idle 10 ms asyncio timer in another process) and the load average.

The largest N that meets every goal in every run (p99 tick lateness < 25 ms, p99 ack < 50 ms,
p99 client round trip < 100 ms) is printed at the end.

    .venv/bin/python bench/shard.py --trials 250,500,750,1000 --seconds 20 --repeat 3

Needs Debian's postgresql and haproxy (``bash scripts/setup.sh --with-postgres --with-proxy``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import secrets
import sys
import tempfile
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench import load  # noqa: E402
from bench.load_setup import server_env, stop_clients  # noqa: E402
from tests.live.server_process import ProxyProcess, ServerProcess, kill_tree  # noqa: E402
from tests.pg import Cluster  # noqa: E402


def _database_and_proxy(cluster: Cluster, proxy: ProxyProcess) -> list[psutil.Process]:
    """This run's PostgreSQL processes (its postmaster and backends) and its HAProxy."""
    found = []
    try:
        postmaster = int((cluster.data / "postmaster.pid").read_text().split()[0])
        root = psutil.Process(postmaster)
        found += [root, *root.children(recursive=True)]
    except (OSError, ValueError, psutil.Error):
        pass
    if proxy.proc is not None:
        found.append(psutil.Process(proxy.proc.pid))
    return found


class Fleet:
    """W workers and the proxy on one new database of ``cluster``."""

    def __init__(self, cluster: Cluster, n: int, args: argparse.Namespace, tmp: Path) -> None:
        self.cluster = cluster
        self.db_url = cluster.new_database()
        env = {
            **server_env(n, args.checkpoint_ticks),
            "SARTRUST_SECRET_KEY": secrets.token_urlsafe(48),  # one login works on every worker
        }
        self.workers = [
            ServerProcess(self.db_url, tmp / f"w{k}.log", "--hosting", "shared",
                          "--worker-name", f"w{k}", "--time-scale", str(args.time_scale), env=env)
            for k in range(args.workers)
        ]  # fmt: skip
        self.workers[0].add_experimenter(load.BENCH_EMAIL, load.BENCH_PASSWORD)
        self.proxy = ProxyProcess(
            [f"127.0.0.1:{w.port}" for w in self.workers], tmp / "proxy.log", inter="1s"
        )

    def start(self, nice: int | None) -> Fleet:
        for w in self.workers:
            w.start(timeout=120)
            w.login(load.BENCH_EMAIL, load.BENCH_PASSWORD)  # metrics are behind the login
            if nice is not None:
                os.setpriority(os.PRIO_PROCESS, w.proc.pid, nice)
        self.proxy.start()
        return self

    def stop(self) -> None:
        self.proxy.stop()
        for w in self.workers:
            if w.proc is not None and w.proc.poll() is None:
                kill_tree(w.proc)  # by PID: the worker, its writer and fit processes


def _patiently(call, path: str):
    """A request to a worker that a saturated machine may answer late: tried a few times."""
    for _ in range(5):
        try:
            return call(path)
        except (TimeoutError, OSError):
            time.sleep(1)
    return call(path)


def _new_trial(proxy: ProxyProcess, seed: int) -> str:
    for attempt in range(20):  # a worker briefly out of the proxy (slow health check): again
        try:
            return proxy.new_trial(seed=seed)
        except AssertionError:
            time.sleep(0.5 * (attempt + 1))
    return proxy.new_trial(seed=seed)


async def measure(fleet: Fleet, n: int, args: argparse.Namespace) -> dict:
    proxy = fleet.proxy
    tokens = [_new_trial(proxy, i) for i in range(n)]
    clients = await load.start_clients(proxy, tokens, args.clients, args.rate)
    try:
        await asyncio.sleep(args.warmup)
        for w in fleet.workers:
            _patiently(w.post, "/api/metrics/reset")
        servers = [psutil.Process(w.proc.pid) for w in fleet.workers]
        writers = [c for s in servers for c in s.children()]
        client_ps = [psutil.Process(c.pid) for c in clients]
        others = _database_and_proxy(fleet.cluster, proxy)
        me = psutil.Process()
        reference = await asyncio.create_subprocess_exec(
            sys.executable, "-c", load.REFERENCE, str(args.seconds), stdout=asyncio.subprocess.PIPE
        )
        await load.tell(clients, "measure")

        def cpu(ps):
            return sum(load._cpu(p) for p in ps)

        s0, w0, k0, o0, m0 = cpu(servers), cpu(writers), cpu(client_ps), cpu(others), cpu([me])
        t0, load0 = time.perf_counter(), os.getloadavg()[0]
        await asyncio.sleep(args.seconds)
        s1, w1, k1, o1, m1 = cpu(servers), cpu(writers), cpu(client_ps), cpu(others), cpu([me])
        t1, load1 = time.perf_counter(), os.getloadavg()[0]
        metrics = [_patiently(w.get, "/api/metrics") for w in fleet.workers]
        await load.tell(clients, "stop")
        reports = []
        for c in clients:
            reports.append(json.loads(await asyncio.wait_for(c.stdout.readline(), timeout=60)))
            await c.wait()
        ref = json.loads((await reference.communicate())[0])
    finally:
        await stop_clients(clients)
    wall = t1 - t0
    hosted = [m["running"] for m in metrics]
    room_ticks = sum(m["tick_lateness"]["n"] for m in metrics)

    def worst(key: str, q: str) -> float | None:
        vals = [m[key][q] for m in metrics if m[key].get(q) is not None]
        return max(vals) if vals else None

    def worst_of(getter) -> dict:
        vals = [getter(m) for m in metrics]
        vals = [v for v in vals if v]
        out: dict = {}
        for v in vals:
            for k, x in v.items():
                if isinstance(x, int | float) and (k not in out or x > out[k]):
                    out[k] = x
        return out

    stages = {}
    for name in load.STAGE_LABELS:
        stages[name] = worst_of(lambda m, name=name: m.get("stages", {}).get(name))
    commits = sum(m.get("commits", m["write_seconds"]["n"]) for m in metrics)
    return {
        "trials": n,
        "running": sum(hosted),
        "hosted_per_worker": hosted,
        "tick_lateness": {"p50_ms": worst("tick_lateness", "p50_ms"),
                          "p99_ms": worst("tick_lateness", "p99_ms")},
        "ack_latency": {"p50_ms": worst("ack_latency", "p50_ms"),
                        "p99_ms": worst("ack_latency", "p99_ms")},
        "batches_per_commit": worst_of(lambda m: m["batches_per_commit"]),
        "rows_per_commit": worst_of(lambda m: m.get("rows_per_commit")),
        "commits_per_s": round(commits / wall, 1),
        "stages": stages,
        "checkpoint": {},
        "loop_lag": worst_of(lambda m: m.get("loop_lag")),
        "loop_busy": worst_of(lambda m: m.get("loop_busy")),
        "skipped_ticks": sum(m["skipped_ticks"] for m in metrics),
        **load.round_trips(reports),
        # CPU per room-tick stepped (all workers): far less sensitive to a busy machine
        "server_us_per_room_tick": load._per(s1 - s0, room_ticks),
        "writer_us_per_room_tick": load._per(w1 - w0, room_ticks),
        "clients_us_per_room_tick": load._per((k1 - k0) + (m1 - m0), room_ticks),
        "server_cpu_pct": round(100 * (s1 - s0) / wall, 1),
        "writer_cpu_pct": round(100 * (w1 - w0) / wall, 1),
        "client_cpu_pct": round(100 * ((k1 - k0) + (m1 - m0)) / wall, 1),
        "postgres_haproxy_cpu_pct": round(100 * (o1 - o0) / wall, 1),
        **load.clients_and_reference(clients, reports, ref, (load0, load1)),
    }  # fmt: skip


def run_one(cluster: Cluster, n: int, args: argparse.Namespace) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="sartrust-shard-"))
    fleet = Fleet(cluster, n, args, tmp)
    try:
        fleet.start(args.nice)
        return asyncio.run(measure(fleet, n, args))
    finally:
        fleet.stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", default="250,500,750,1000", help="N, or a comma list")
    parser.add_argument("--seconds", type=float, default=20.0, help="measured seconds per run")
    parser.add_argument("--warmup", type=float, default=5.0)
    parser.add_argument("--rate", type=float, default=0.5, help="inputs per second per client")
    parser.add_argument("--time-scale", type=float, default=1.0)
    parser.add_argument("--checkpoint-ticks", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--clients", type=int, default=2, help="load client processes")
    parser.add_argument("--repeat", type=int, default=1, help="runs per N (medians reported)")
    parser.add_argument("--nice", type=int, default=None, help="niceness of the workers")
    parser.add_argument(
        "--pg-fast", action="store_true",
        help="PostgreSQL without fsync and synchronous commits (not durable; for comparison)",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print raw results as JSON lines")
    args = parser.parse_args(argv)
    if not ProxyProcess.available():
        print("bench/shard.py: haproxy is missing (bash scripts/setup.sh --with-proxy)")
        return 2
    ns = [int(x) for x in args.trials.split(",")]
    cluster = Cluster().start(durable=not args.pg_fast)
    try:
        version = cluster.bin.parent.name
        print(
            f"machine: {platform.node()}, {os.cpu_count()} cpus, "
            f"{psutil.virtual_memory().total / 2**30:.0f} GiB, load average {os.getloadavg()}; "
            f"PostgreSQL {version} (fsync {'off' if args.pg_fast else 'on'}, synchronous_commit "
            f"{'off' if args.pg_fast else 'on'}), {args.workers} workers behind HAProxy "
            f"(sartrust proxy-config), {args.clients} client process(es), nice {args.nice}, "
            f"{args.seconds:g} s per run after {args.warmup:g} s warm-up",
            flush=True,
        )
        best = best_server = None
        for n in ns:
            runs = [run_one(cluster, n, args) for _ in range(args.repeat)]
            for r in runs:
                if args.json:
                    print(json.dumps(r))
                print(
                    f"      N={n}: trials hosted per worker {r['hosted_per_worker']}, PostgreSQL + "
                    f"HAProxy CPU {r['postgres_haproxy_cpu_pct']}%, load average "
                    f"{r['load_average'][0]}-{r['load_average'][1]}, client errors "
                    f"{r['client_errors']}, sockets closed {r['client_closed']}",
                    flush=True,
                )
            ok, server_ok = load.report(n, runs)
            if ok:
                best = n
            if server_ok:
                best_server = n
        print(
            f"\nlargest N meeting every goal in every run (p99 tick lateness < {load.GOAL_MS:g} "
            f"ms, p99 ack < {load.GOAL_ACK_MS:g} ms, p99 client round trip < "
            f"{load.GOAL_RTT_MS:g} ms), {args.workers} workers on PostgreSQL: {best}"
        )
        print(
            f"largest N meeting the server goals in every run (p99 tick lateness < "
            f"{load.GOAL_MS:g} ms, p99 ack < {load.GOAL_ACK_MS:g} ms, no skipped ticks), "
            f"{args.workers} workers on PostgreSQL: {best_server}"
        )
        print(
            "(tick lateness and ack latency: the worse worker's; round trips: all clients; "
            "server CPU = the workers summed, % of one core; ref = p99 lateness of an idle "
            "asyncio 10 ms timer in another process)"
        )
    finally:
        cluster.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
