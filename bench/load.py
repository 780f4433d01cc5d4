"""Load test of the live server: N trials, N websocket clients, Poisson inputs.

Starts ``sartrust serve`` as a subprocess on loopback (fresh SQLite file), creates N demo trials,
opens one websocket client per trial in this process, and has each send participant inputs as a
Poisson stream (default 0.5 per second). After a warm-up it resets the server's metrics, runs for
S seconds, and prints, as measured by the server:

- tick lateness p50/p99: when a room's step began minus its scheduled tick start;
- ack latency p50/p99: when an ack was written to the socket minus the start of the tick that
  applied the input (the input waits for its tick, is applied, committed, then acked);

plus the client-side round trip (send -> ack received), the server process's CPU (psutil, % of
one core) and this client process's CPU. ``--trials 50,100,200,500`` runs each N against a fresh
server and prints a table with the largest N meeting both p99 < 25 ms.

    .venv/bin/python bench/load.py --trials 50,100,200,500 --seconds 20
    .venv/bin/python bench/load.py --trials 200 --seconds 20 --profile /tmp/server.prof
    .venv/bin/python bench/load.py --trials 200 --mixed --repeat 3   # + study pages and fits

``--db postgresql`` runs the same on a throwaway PostgreSQL cluster the bench starts (Debian's
``initdb``/``pg_ctl``, as in tests/pg.py; a new database per run), ``--db URL`` on that database.

``--mixed`` adds study traffic during the measured seconds (``bench/mixed.py``): trust-survey
submissions, each with its grounding fit, and newcomers walking the first pages.

The machine may be shared: repeat runs and quote medians.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from app.live.client import TrialClient  # noqa: E402
from tests.live.server_process import ServerProcess  # noqa: E402

GOAL_MS = 25.0
BENCH_EMAIL, BENCH_PASSWORD = "bench@localhost", "bench password, local only"

#: reference, run alongside each measurement: an idle asyncio loop ticking every 10 ms in its own
#: process. Its lateness is the scheduling noise of this machine at that moment.
REFERENCE = r"""
import asyncio, json, sys, time
async def main(seconds):
    loop = asyncio.get_running_loop()
    late, t = [], loop.time()
    end = t + seconds
    while t < end:
        t += 0.01
        await asyncio.sleep(max(0.0, t - loop.time()))
        late.append(loop.time() - t)
    late.sort()
    print(json.dumps({"p50_ms": 1000 * late[len(late) // 2],
                      "p99_ms": 1000 * late[int(0.99 * (len(late) - 1))]}))
asyncio.run(main(float(sys.argv[1])))
"""


def random_input(rng: random.Random) -> dict:
    kind = rng.choice(
        ["inquire", "inquire", "instruct", "instruct", "move", "search", "treat", "shut_gas"]
    )
    if kind == "inquire":
        return {"kind": "inquire", "robot": rng.choice(["R1", "R2"])}
    if kind == "instruct":
        return {
            "kind": "instruct",
            "robot": rng.choice(["R1", "R2"]),
            "building": rng.randint(1, 6),
        }
    if kind == "move":
        return {"kind": "move", "target": rng.choice([1, 2, 3, 4, 5, 6, "shelter"])}
    return {"kind": kind}


async def participant(url: str, rate: float, stop: asyncio.Event, rtts: list, seed: int) -> int:
    rng = random.Random(seed)
    client = await TrialClient.connect(url, timeout=30)
    sent = 0
    try:
        while not stop.is_set():
            await asyncio.sleep(rng.expovariate(rate))
            if stop.is_set() or client.ended is not None:
                break
            t0 = time.perf_counter()
            seq = await client.send_input(random_input(rng))
            sent += 1

            def record(fut, t0=t0):
                if not fut.cancelled() and fut.exception() is None:
                    rtts.append(time.perf_counter() - t0)

            asyncio.ensure_future(client.wait_ack(seq, timeout=30)).add_done_callback(record)
    finally:
        await client.close()
    return sent


async def drive(
    server: ServerProcess, n: int, seconds: float, warmup: float, rate: float, mixed=None,
    watchers: int = 0,
):
    tokens = [server.new_trial(seed=i) for i in range(n)]
    watching, watch_stop = [], asyncio.Event()
    if watchers:  # K experimenters on the monitor of a study of these N participants
        from bench import watchers as console

        console.seed_participants(server.db_url, tokens)
        watching = [
            asyncio.create_task(console.watcher(
                server.base, BENCH_EMAIL, BENCH_PASSWORD, tokens[k % n], watch_stop))
            for k in range(watchers)
        ]  # fmt: skip
    stop = asyncio.Event()
    rtts: list[float] = []
    tasks = [
        asyncio.create_task(participant(f"{server.ws_base}/ws/trial/{t}", rate, stop, rtts, seed=i))
        for i, t in enumerate(tokens)
    ]
    study_stop = asyncio.Event()
    study = None
    if mixed is not None:  # from the warm-up on: the first fit starts the worker process
        from bench import mixed as mixed_traffic

        prepared, study_rate = mixed
        study = asyncio.create_task(
            mixed_traffic.drive(server.base, prepared, study_rate, study_stop)
        )
    await asyncio.sleep(warmup)
    server.post("/api/metrics/reset")
    rtts.clear()
    proc = psutil.Process(server.proc.pid)
    me = psutil.Process()
    reference = await asyncio.create_subprocess_exec(
        sys.executable, "-c", REFERENCE, str(seconds), stdout=asyncio.subprocess.PIPE
    )
    writer = proc.children()  # the writer process
    c0, m0, t0 = proc.cpu_times(), me.cpu_times(), time.perf_counter()
    w0 = sum(sum(c.cpu_times()[:2]) for c in writer)
    watch_since = time.monotonic()
    await asyncio.sleep(seconds)
    c1, m1, t1 = proc.cpu_times(), me.cpu_times(), time.perf_counter()
    w1 = sum(sum(c.cpu_times()[:2]) for c in writer)
    ref = json.loads((await reference.communicate())[0])
    metrics = server.get("/api/metrics")
    study_stop.set()
    study_summary = (await study).summary() if study is not None else None
    watch_stop.set()
    watch_summary = None
    if watching:
        from bench import watchers as console

        watch_summary = console.summary(await asyncio.gather(*watching), watch_since)
    stop.set()
    sent = sum(await asyncio.gather(*tasks))
    wall = t1 - t0
    return {
        "trials": n,
        "running": metrics["running"],
        "tick_lateness": metrics["tick_lateness"],
        "ack_latency": metrics["ack_latency"],
        "step_ms_per_slot": metrics["step_seconds"],
        "write": metrics["write_seconds"],
        "batches_per_commit": metrics["batches_per_commit"],
        "skipped_ticks": metrics["skipped_ticks"],
        "rtt_p50_ms": round(1000 * statistics.median(rtts), 2) if rtts else None,
        "rtt_p99_ms": round(1000 * _pct(rtts, 99), 2) if rtts else None,
        "server_cpu_pct": round(100 * ((c1.user - c0.user) + (c1.system - c0.system)) / wall, 1),
        "writer_cpu_pct": round(100 * (w1 - w0) / wall, 1),
        "client_cpu_pct": round(100 * ((m1.user - m0.user) + (m1.system - m0.system)) / wall, 1),
        "inputs_sent": sent,
        "reference_p50_ms": round(ref["p50_ms"], 2),
        "reference_p99_ms": round(ref["p99_ms"], 2),
        "study": study_summary,
        "watchers": watch_summary,
    }


def _pct(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, round(q / 100 * (len(values) - 1)))]


def run_one(n: int, args: argparse.Namespace) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="sartrust-bench-"))
    env = {
        "SARTRUST_METRICS_ENABLED": "1",
        "SARTRUST_LIVE__DEMO_MAX_TRIALS": str(n + 10),
        "SARTRUST_LIVE__PAUSE_LIMIT": "3600",
        "SARTRUST_LIVE__MAX_CONNECTIONS": "4",
        "SARTRUST_SQLITE_SYNCHRONOUS": args.synchronous,
        "SARTRUST_LIVE__CHECKPOINT_TICKS": str(args.checkpoint_ticks),
        # every load client comes from one address, so its per-address limits are lifted
        "SARTRUST_LIMITS__DEMO_TRIALS": "100000/hour",
        "SARTRUST_LIMITS__WEBSOCKET_CONNECTS": "100000/minute",
        "SARTRUST_LIMITS__STUDY_ENTRIES": "100000/hour",
        "SARTRUST_LIMITS__PAGES": "100000/minute",
    }
    extra = ["--time-scale", str(args.time_scale)]
    db_url = bench_database(args, tmp)
    mixed = None
    if args.mixed:
        from bench import mixed as mixed_traffic

        n_waiting = int(args.mixed_rate * (args.seconds + args.warmup)) + 5
        mixed = (mixed_traffic.prepare(db_url, n_waiting), args.mixed_rate)
    server = ServerProcess(db_url, tmp / "server.log", *extra, env=env)
    server.add_experimenter(BENCH_EMAIL, BENCH_PASSWORD)
    server.start()
    server.login(BENCH_EMAIL, BENCH_PASSWORD)  # metrics are behind the console's login
    if args.nice is not None:  # server, clients (this process) and the reference alike
        os.setpriority(os.PRIO_PROCESS, server.proc.pid, args.nice)
        os.setpriority(os.PRIO_PROCESS, 0, args.nice)
    spy = None
    if args.profile:
        import shutil
        import subprocess

        exe = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
        spy = subprocess.Popen(
            [exe, "record", "--pid", str(server.proc.pid), "--rate", "200", "--format", "raw", "--threads", "--gil",
             "--duration", str(int(args.warmup + args.seconds)), "-o", f"{args.profile}.{n}.txt",
             "--nonblocking"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
    try:
        result = asyncio.run(drive(server, n, args.seconds, args.warmup, args.rate, mixed, args.watchers))
    finally:
        if spy is not None:
            spy.wait(30)
        server.stop()
    if spy is not None:
        result["profile"] = summarise_profile(Path(f"{args.profile}.{n}.txt"))
    return result


#: frames whose inclusive share of the server's samples says where the time goes
PROFILE_BUCKETS = {
    "engine step (game.step)": "step (app/game/engine.py",
    "human view + patch (game.human_view_patch)": "_refresh_view (app/game/view_cache.py",
    "room rows (stage rows)": "(app/live/staging.py",
    "room.step total": "step (app/live/room.py",
    "db write (writer thread)": "write_sets (app/live/writer.py",
    "websocket send": "send_text (",
    "websocket receive/handle": "handle_text (app/live/room.py",
    "json encode": "dumps (app/live/encoding.py",
    "idle (epoll wait)": "select (",
}


def summarise_profile(path: Path) -> dict[str, float]:
    """Inclusive % of samples per bucket, from py-spy's raw (collapsed stack) output."""
    total = 0
    counts = dict.fromkeys(PROFILE_BUCKETS, 0)
    if not path.exists():
        return {}
    for line in path.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        if not n.isdigit():
            continue
        total += int(n)
        for name, needle in PROFILE_BUCKETS.items():
            if needle in stack:
                counts[name] += int(n)
    return {k: round(100 * v / total, 1) for k, v in counts.items()} if total else {}


def bench_database(args: argparse.Namespace, tmp: Path) -> str:
    """The run's database: a new SQLite file; ``--db postgresql``: a new database of the
    throwaway cluster (tests/pg.py); any other ``--db``: that URL as it is."""
    if args.db is None:
        return f"sqlite:///{tmp / 'bench.sqlite'}"
    if args.db == "postgresql":
        return args.pg_cluster.new_database()
    return args.db


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", default="50", help="N, or a comma list: 50,100,200,500")
    parser.add_argument("--seconds", type=float, default=20.0, help="measured seconds per N")
    parser.add_argument("--warmup", type=float, default=5.0)
    parser.add_argument("--rate", type=float, default=0.5, help="inputs per second per client")
    parser.add_argument("--time-scale", type=float, default=1.0)
    parser.add_argument("--synchronous", default="FULL", choices=("FULL", "NORMAL"))
    parser.add_argument("--checkpoint-ticks", type=int, default=10)
    parser.add_argument(
        "--nice",
        type=int,
        default=None,
        help="run server, clients and reference at this niceness (e.g. -10 on a shared machine)",
    )
    parser.add_argument("--repeat", type=int, default=1, help="runs per N (medians reported)")
    parser.add_argument("--profile", default=None, help="write a cProfile of the server here")
    parser.add_argument("--json", action="store_true", help="print raw results as JSON lines")
    parser.add_argument(
        "--mixed", action="store_true", help="add study page submissions and grounding fits"
    )
    parser.add_argument(
        "--mixed-rate", type=float, default=2.0, help="fits and newcomers per second (--mixed)"
    )
    parser.add_argument(
        "--watchers", type=int, default=0,
        help="K experimenters watching the console's monitor and one live trial each",
    )  # fmt: skip
    parser.add_argument(
        "--db", default=None,
        help="database: a SQLAlchemy URL (postgresql+psycopg://...), or 'postgresql' for a "
        "throwaway cluster started by the bench (default: a new SQLite file per run)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    args.pg_cluster = None
    if args.db == "postgresql":
        from tests.pg import Cluster

        args.pg_cluster = Cluster().start()
    try:
        return _run(args)
    finally:
        if args.pg_cluster is not None:
            args.pg_cluster.stop()


def _run(args: argparse.Namespace) -> int:
    ns = [int(x) for x in args.trials.split(",")]
    db = "sqlite (a new file per run)" if args.db is None else args.db.split("@")[-1]
    print(f"machine: {os.cpu_count()} cpus, load average {os.getloadavg()}; database {db}")
    print(
        f"{'N':>5} {'lat p50':>8} {'lat p99':>8} {'ack p50':>8} {'ack p99':>8} "
        f"{'rtt p99':>8} {'srv cpu':>8} {'db cpu':>7} {'cli cpu':>8} {'commit':>7} {'skip':>5} "
        f"{'ref p99':>8} {'ratio':>6}  ok"
    )
    best = None
    for n in ns:
        runs = [run_one(n, args) for _ in range(args.repeat)]
        for r in runs:
            if args.json:
                print(json.dumps(r))
            if r.get("study"):
                print(f"      study traffic N={n}: {r['study']}")
            if r.get("watchers"):
                print(f"      console watchers N={n}: {r['watchers']}")
            if r.get("profile"):
                print(f"      profile N={n} (inclusive % of samples): {r['profile']}")

        def med(f, runs_=runs):
            vals = [f(r) for r in runs_ if f(r) is not None]
            return statistics.median(vals) if vals else float("nan")

        lat50 = med(lambda r: r["tick_lateness"]["p50_ms"])
        lat99 = med(lambda r: r["tick_lateness"]["p99_ms"])
        ack50 = med(lambda r: r["ack_latency"]["p50_ms"])
        ack99 = med(lambda r: r["ack_latency"]["p99_ms"])
        rtt99 = med(lambda r: r["rtt_p99_ms"])
        cpu = med(lambda r: r["server_cpu_pct"])
        ccpu = med(lambda r: r["client_cpu_pct"])
        wcpu = med(lambda r: r["writer_cpu_pct"])
        commit = med(lambda r: r["write"]["p50_ms"])
        skip = med(lambda r: r["skipped_ticks"])
        ref99 = med(lambda r: r["reference_p99_ms"])
        ok = lat99 < GOAL_MS and ack99 < GOAL_MS
        if ok:
            best = n
        print(
            f"{n:>5} {lat50:>8.2f} {lat99:>8.2f} {ack50:>8.2f} {ack99:>8.2f} {rtt99:>8.1f} "
            f"{cpu:>7.0f}% {wcpu:>6.0f}% {ccpu:>7.0f}% {commit:>7.2f} {skip:>5.0f} {ref99:>8.2f} "
            f"{lat99 / max(ref99, 0.01):>6.1f}  {'yes' if ok else 'no'}",
            flush=True,
        )
    print(f"largest N meeting p99 tick lateness and p99 ack latency < {GOAL_MS} ms: {best}")
    print("(times in ms; lat = tick lateness, ack = ack latency, both measured by the server;")
    print(
        " rtt = client send -> ack received; cpu in % of one core (srv = server process, db = its"
        " writer process, cli = this client process); commit = p50 transaction;"
    )
    print(" ref = p99 lateness of an idle asyncio 10 ms timer in another process, same moment;")
    print(" ratio = lat p99 / ref p99)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
