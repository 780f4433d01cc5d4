"""Load test of the live server: N trials, N websocket participants, Poisson inputs.

Starts ``sartrust serve`` as a subprocess on loopback (fresh SQLite file), creates N demo trials,
and drives one participant per trial from ``--clients`` client processes (``bench/load_client.py``:
bare websocket clients that do not decode tick messages), each sending inputs as a Poisson stream
(default 0.5 per second). After a warm-up it resets the server's metrics, runs for S seconds, and
prints:

- what a participant feels, on the client's clock: the round trip from an input sent to its ack
  received (``rtt ack``), and to the first tick message showing its effect (``rtt tick``);
- as measured by the server: tick lateness (a room's step start minus its scheduled tick start)
  and ack latency (ack written to the socket minus the start of the tick that applied it);
- the stages of that path (room step, hand-off to the writer, wait, statements, sync, reply to
  the loop, ack send), commits per second and write sets per commit, WAL checkpoints, the event
  loop's lag and busy share; server, writer and client CPU (% of one core);
- a reference measured at the same moment: the p99 lateness of an idle asyncio 10 ms timer in
  another process (the machine's own scheduling noise), and the load average.

``--repeat R`` gives medians with the range (min-max) of R runs per N. ``--disk-sync-ms X``
emulates a slower disk: the writer sleeps X ms after every commit (a bench-only setting,
``SARTRUST_LIVE__DISK_SYNC_DELAY``). ``--commit-interval-ms X`` sets the writer's least time
between the starts of two commits (``SARTRUST_LIVE__COMMIT_INTERVAL``; a ``--reference``
checkout must know the setting).

    .venv/bin/python bench/load.py --trials 200,500 --seconds 20 --repeat 3
    .venv/bin/python bench/load.py --trials 500 --disk-sync-ms 10 --repeat 3
    .venv/bin/python bench/load.py --trials 200 --seconds 20 --profile /tmp/server.prof
    .venv/bin/python bench/load.py --trials 200 --mixed --repeat 3   # + study pages and fits

``--db postgresql`` runs the same on a throwaway PostgreSQL cluster the bench starts (Debian's
``initdb``/``pg_ctl``, as in tests/pg.py; a new database per run), ``--db URL`` on that database.

``--mixed`` adds study traffic during the measured seconds (``bench/mixed.py``): trust-survey
submissions, each with its grounding fit, and newcomers walking the first pages.
``--watchers K`` adds K experimenters on the console's monitor (``bench/watchers.py``).

``--reference DIR`` runs the server of another checkout too (``git worktree add DIR COMMIT``,
with its own ``.venv``), alternating with this code's in each repeat, and prints both and the
ratios of their medians. ``--cprofile FILE`` runs the server under cProfile (its main thread).

``--server-cpus 0 --client-cpus 1`` pins the server and every process it starts (its writer,
its fit worker) to CPU 0 and this process with everything it starts (the load clients, the
reference timer, a PostgreSQL cluster of ``--db postgresql``) to CPU 1 (``sched_setaffinity``,
what ``taskset`` does): the server then runs on one core, as on a lab's smallest VM, and the
clients do not take its CPU.

The machine may be shared: repeat runs and quote medians with the load average printed.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.load_client import CONNECT_SECONDS, random_input  # noqa: E402, F401 (bench/step_cost.py imports it)
from bench.load_setup import server_env, stop_clients  # noqa: E402
from tests.live.server_process import ServerProcess  # noqa: E402

#: the goals (ms): p99 tick lateness, p99 ack latency, p99 client round trip (send -> ack)
GOAL_MS = 25.0
GOAL_ACK_MS = 50.0
GOAL_RTT_MS = 100.0
#: a client process reports all its samples on one line (megabytes at 500 trials)
RESULT_LINE_LIMIT = 2**28
CLIENT = Path(__file__).with_name("load_client.py")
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


async def start_clients(server: ServerProcess, tokens: list[str], procs: int, rate: float):
    """``procs`` client processes sharing the trials; returns them once all are connected."""
    shares = [tokens[k::procs] for k in range(procs) if tokens[k::procs]]
    clients = []
    for k, share in enumerate(shares):
        clients.append(
            await asyncio.create_subprocess_exec(
                sys.executable, str(CLIENT), server.ws_base, str(rate), str(k), *share,
                stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
                limit=RESULT_LINE_LIMIT,
            )
        )  # fmt: skip
    for c in clients:
        line = await asyncio.wait_for(c.stdout.readline(), timeout=CONNECT_SECONDS + 60)
        if not line:
            raise RuntimeError("a load client process exited before its clients connected")
    return clients


async def tell(clients, word: str) -> None:
    for c in clients:
        c.stdin.write(word.encode() + b"\n")
        await c.stdin.drain()


def _cpu(p: psutil.Process) -> float:
    try:
        t = p.cpu_times()
    except psutil.Error:
        return 0.0
    return t.user + t.system


def _sys(p: psutil.Process) -> float:
    """The kernel's share of ``p``'s CPU (its system calls: on loopback a socket write also
    runs the receiving side's TCP in the sender's context)."""
    try:
        return p.cpu_times().system
    except psutil.Error:
        return 0.0


async def drive(
    server: ServerProcess,
    n: int,
    seconds: float,
    warmup: float,
    rate: float,
    mixed=None,
    watchers: int = 0,
    client_procs: int = 2,
    on_connected=None,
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
    clients = await start_clients(server, tokens, client_procs, rate)
    if on_connected is not None:  # the profile covers the warm-up and the window, not the set-up
        on_connected()
    try:
        return await _measure(server, clients, n, seconds, warmup, mixed, watching, watch_stop)
    finally:
        await stop_clients(clients)


async def _measure(server, clients, n, seconds, warmup, mixed, watching, watch_stop):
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
    proc = psutil.Process(server.proc.pid)
    writer = proc.children()  # the writer process (and the fit worker, with --mixed)
    client_ps = [psutil.Process(c.pid) for c in clients]
    me = psutil.Process()
    reference = await asyncio.create_subprocess_exec(
        sys.executable, "-c", REFERENCE, str(seconds), stdout=asyncio.subprocess.PIPE
    )
    await tell(clients, "measure")
    c0, m0, t0 = _cpu(proc), _cpu(me), time.perf_counter()
    s0 = _sys(proc)
    w0 = sum(_cpu(c) for c in writer)
    k0 = sum(_cpu(c) for c in client_ps)
    load0 = os.getloadavg()[0]
    watch_since = time.monotonic()
    await asyncio.sleep(seconds)
    c1, m1, t1 = _cpu(proc), _cpu(me), time.perf_counter()
    s1 = _sys(proc)
    w1 = sum(_cpu(c) for c in writer)
    k1 = sum(_cpu(c) for c in client_ps)
    load1 = os.getloadavg()[0]
    metrics = server.get("/api/metrics")
    await tell(clients, "stop")
    reports = []
    for c in clients:
        line = await asyncio.wait_for(c.stdout.readline(), timeout=60)
        reports.append(json.loads(line))
        await c.wait()
    ref = json.loads((await reference.communicate())[0])
    study_stop.set()
    study_summary = (await study).summary() if study is not None else None
    watch_stop.set()
    watch_summary = None
    if watching:
        from bench import watchers as console

        watch_summary = console.summary(await asyncio.gather(*watching), watch_since)
    wall = t1 - t0
    return {
        "trials": n,
        "running": metrics["running"],
        "tick_lateness": metrics["tick_lateness"],
        "ack_latency": metrics["ack_latency"],
        "step_ms_per_slot": metrics["step_seconds"],
        "write": metrics["write_seconds"],
        "batches_per_commit": metrics["batches_per_commit"],
        "rows_per_commit": metrics.get("rows_per_commit", _NONE),
        "commits_per_s": round(metrics.get("commits", metrics["write_seconds"]["n"]) / wall, 1),
        "stages": metrics.get("stages", {}),  # (older servers: none)
        "checkpoint": metrics.get("checkpoint", _NONE),
        "checkpoint_pages": metrics.get("checkpoint_pages", _NONE),
        "loop_lag": metrics.get("loop_lag", _NONE),
        "loop_busy": metrics.get("loop_busy", _NONE),
        "skipped_ticks": metrics["skipped_ticks"],
        **round_trips(reports),
        "server_cpu_pct": round(100 * (c1 - c0) / wall, 1),
        # CPU per room-tick stepped in the window: far less sensitive to a busy machine
        "server_us_per_room_tick": _per(c1 - c0, metrics["tick_lateness"]["n"]),
        "server_sys_us_per_room_tick": _per(s1 - s0, metrics["tick_lateness"]["n"]),
        "writer_us_per_room_tick": _per(w1 - w0, metrics["tick_lateness"]["n"]),
        "clients_us_per_room_tick": _per(k1 - k0, metrics["tick_lateness"]["n"]),
        "writer_cpu_pct": round(100 * (w1 - w0) / wall, 1),
        "client_cpu_pct": round(100 * ((k1 - k0) + (m1 - m0)) / wall, 1),
        **clients_and_reference(clients, reports, ref, (load0, load1)),
        "study": study_summary,
        "watchers": watch_summary,
    }


_NONE: dict = {}


def _per(cpu_seconds: float, room_ticks: int) -> float | None:
    return round(1e6 * cpu_seconds / room_ticks, 1) if room_ticks else None


def _ms(values, q):
    return round(1000 * _pct(values, q), 2) if values else None


def _pct(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, round(q / 100 * (len(values) - 1)))]


def parse_cpus(text: str) -> list[int]:
    """``0``, ``0,1`` or ``0-3`` as a sorted list of CPUs this process may use."""
    cpus: set[int] = set()
    for part in text.split(","):
        first, _, last = part.strip().partition("-")
        cpus.update(range(int(first), int(last or first) + 1))
    allowed = os.sched_getaffinity(0)
    if not cpus or not cpus <= allowed:
        raise argparse.ArgumentTypeError(f"CPUs {text!r}: this machine offers {sorted(allowed)}")
    return sorted(cpus)


def pin_tree(pid: int, cpus: list[int]) -> None:
    """Pin process ``pid`` and its descendants to ``cpus`` (children started later inherit)."""
    root = psutil.Process(pid)
    for p in [root, *root.children(recursive=True)]:
        with contextlib.suppress(psutil.NoSuchProcess):
            p.cpu_affinity(cpus)


def run_one(n: int, args: argparse.Namespace, checkout: Path | None = None, tag: str = "") -> dict:
    """One run at N trials, of this checkout's server or of ``checkout``'s (a reference)."""
    tmp = Path(tempfile.mkdtemp(prefix="sartrust-bench-"))
    env = {
        **server_env(n, args.checkpoint_ticks),
        "SARTRUST_LIVE__MAX_CONNECTIONS": "4",
        "SARTRUST_SQLITE_SYNCHRONOUS": args.synchronous,
        # bench only: the writer sleeps this long after each commit (an emulated slower disk)
        "SARTRUST_LIVE__DISK_SYNC_DELAY": str(args.disk_sync_ms / 1000),
    }
    if args.commit_interval_ms:  # fewer commits, for acks up to that much later
        env["SARTRUST_LIVE__COMMIT_INTERVAL"] = str(args.commit_interval_ms / 1000)
    if args.wal_checkpoint == "sqlite":  # SQLite's own checkpoints, inside the commits
        env["SARTRUST_LIVE__WAL_CHECKPOINT_INTERVAL"] = "0"
    extra = ["--time-scale", str(args.time_scale)]
    db_url = bench_database(args, tmp)
    mixed = None
    if args.mixed:
        from bench import mixed as mixed_traffic

        n_waiting = int(args.mixed_rate * (args.seconds + args.warmup)) + 5
        mixed = (mixed_traffic.prepare(db_url, n_waiting), args.mixed_rate)
    launcher: tuple[str, ...] = ()
    if args.cprofile:  # the server's main thread under cProfile, written when it stops
        profiled = str(Path(__file__).with_name("cprofile_server.py"))
        launcher = (profiled, f"{args.cprofile}.{tag or 'this'}.{n}")
    server = ServerProcess(
        db_url, tmp / "server.log", *extra, env=env, checkout=checkout, launcher=launcher
    )
    server.http_timeout = 120.0  # a saturated server (the point of some runs) answers slowly
    server.add_experimenter(BENCH_EMAIL, BENCH_PASSWORD)
    server.start()
    server.login(BENCH_EMAIL, BENCH_PASSWORD)  # metrics are behind the console's login
    if args.server_cpus is not None:  # the server, its writer and fit worker on these
        pin_tree(server.proc.pid, args.server_cpus)
    if args.nice is not None:  # server, clients (this process) and the reference alike
        os.setpriority(os.PRIO_PROCESS, server.proc.pid, args.nice)
        os.setpriority(os.PRIO_PROCESS, 0, args.nice)
    spy = None

    def start_spy() -> None:  # once every client is connected: trial creation is not sampled
        nonlocal spy
        import shutil

        exe = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
        spy = subprocess.Popen(
            [exe, "record", "--pid", str(server.proc.pid), "--rate", "200", "--format", "raw", "--threads", "--gil",
             "--duration", str(int(args.warmup + args.seconds)), "-o", f"{args.profile}.{n}.txt",
             "--nonblocking"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip

    try:
        result = asyncio.run(
            drive(server, n, args.seconds, args.warmup, args.rate, mixed, args.watchers,
                  args.clients, start_spy if args.profile else None)
        )  # fmt: skip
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
    "room rows (stage rows)": "(app/live/rooms/tick_rows.py",
    "room.step total": "step (app/live/rooms/room.py",
    "db hand-off (writer.submit)": "submit (app/live/storage/writer.py",
    "ack callbacks (writer._completed)": "_completed (app/live/storage/writer.py",
    "websocket send": "send_text (",
    "websocket receive/handle": "handle_text (app/live/rooms/room.py",
    "json encode": "dumps (app/live/rooms/encoding.py",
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


def _spread(values: list) -> tuple[float, float, float] | None:
    vals = [v for v in values if v is not None]
    if not vals:
        return None
    return statistics.median(vals), min(vals), max(vals)


def _fmt(spread, digits: int = 1) -> str:
    if spread is None:
        return "-"
    m, lo, hi = spread
    if lo == hi:
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} ({lo:.{digits}f}-{hi:.{digits}f})"


def report(n: int, runs: list[dict]) -> tuple[bool, bool]:
    """Print N's figures: medians (min-max) over the runs; returns whether the goals hold."""

    def sp(f, runs_=runs):
        return _spread([f(r) for r in runs_])

    lat99 = sp(lambda r: r["tick_lateness"]["p99_ms"])
    ack99 = sp(lambda r: r["ack_latency"]["p99_ms"])
    rtt99 = sp(lambda r: r["rtt_p99_ms"])
    skipped = sp(lambda r: r["skipped_ticks"])
    every = [
        r["tick_lateness"]["p99_ms"] is not None
        and r["tick_lateness"]["p99_ms"] < GOAL_MS
        and (r["ack_latency"]["p99_ms"] or 1e9) < GOAL_ACK_MS
        and (r["rtt_p99_ms"] or 1e9) < GOAL_RTT_MS
        for r in runs
    ]
    ok = bool(every) and all(every)
    server_side = [
        r["tick_lateness"]["p99_ms"] is not None
        and r["tick_lateness"]["p99_ms"] < GOAL_MS
        and (r["ack_latency"]["p99_ms"] or 1e9) < GOAL_ACK_MS
        and not r["skipped_ticks"]
        for r in runs
    ]
    print(f"\nN={n}: {len(runs)} run(s), medians (min-max); times in ms")
    rows = [
        ("client round trip: send -> ack  p50", sp(lambda r: r["rtt_p50_ms"])),
        ("client round trip: send -> ack  p99", rtt99),
        ("client round trip: send -> tick p50", sp(lambda r: r["effect_p50_ms"])),
        ("client round trip: send -> tick p99", sp(lambda r: r["effect_p99_ms"])),
        ("tick lateness p50", sp(lambda r: r["tick_lateness"]["p50_ms"])),
        ("tick lateness p99", lat99),
        ("ack latency (server) p50", sp(lambda r: r["ack_latency"]["p50_ms"])),
        ("ack latency (server) p99", ack99),
        ("skipped ticks", skipped),
        ("reference: idle 10 ms timer p99", sp(lambda r: r["reference_p99_ms"])),
        ("load average (start of run)", sp(lambda r: r["load_average"][0])),
        ("server CPU %", sp(lambda r: r["server_cpu_pct"])),
        ("writer CPU %", sp(lambda r: r["writer_cpu_pct"])),
        ("clients CPU % (all client processes)", sp(lambda r: r["client_cpu_pct"])),
        ("server CPU µs per room-tick", sp(lambda r: r.get("server_us_per_room_tick"))),
        (
            "  of which in the kernel (system time)",
            sp(lambda r: r.get("server_sys_us_per_room_tick")),
        ),
        ("writer CPU µs per room-tick", sp(lambda r: r.get("writer_us_per_room_tick"))),
        ("clients CPU µs per room-tick", sp(lambda r: r.get("clients_us_per_room_tick"))),
        ("event loop busy % (mean)", sp(lambda r: _x(r["loop_busy"].get("mean"), 100))),
        (
            "event loop busy % (p99 of 50 ms windows)",
            sp(lambda r: _x(r["loop_busy"].get("p99"), 100)),
        ),
        ("event loop lag p99", sp(lambda r: r["loop_lag"].get("p99_ms"))),
        ("commits per second", sp(lambda r: r["commits_per_s"])),
        ("write sets per commit (mean)", sp(lambda r: r["batches_per_commit"]["mean"])),
        ("rows per commit (mean)", sp(lambda r: r["rows_per_commit"].get("mean"))),
        ("WAL checkpoints (count)", sp(lambda r: r["checkpoint"].get("n"))),
        ("WAL checkpoint p50 / max", None),
        ("inputs sent / acks received", None),
    ]
    for label, value in rows:
        if label.startswith("WAL checkpoint p50"):
            text = (
                f"{_fmt(sp(lambda r: r['checkpoint'].get('p50_ms')))} / "
                f"{_fmt(sp(lambda r: r['checkpoint'].get('max_ms')))}"
            )
        elif label.startswith("inputs sent"):
            text = (
                f"{_fmt(sp(lambda r: r['inputs_sent']), 0)} / "
                f"{_fmt(sp(lambda r: r['acks_received']), 0)}"
            )
        else:
            text = _fmt(value)
        print(f"  {label:<44} {text}")
    print(f"  {'stage':<44} {'p50':>22} {'p99':>22} {'max':>22}")
    for stage in STAGE_LABELS:
        cells = [
            _fmt(sp(lambda r, k=k, stage=stage: r["stages"].get(stage, {}).get(k)), 2)
            for k in ("p50_ms", "p99_ms", "max_ms")
        ]
        print(f"  {STAGE_LABELS[stage]:<44} {cells[0]:>22} {cells[1]:>22} {cells[2]:>22}")
    errors = sum(r["client_errors"] for r in runs)
    if errors:
        print(f"  client errors (error messages received): {errors}")
    print(
        f"  server goals (p99 tick lateness < {GOAL_MS:g}, p99 ack < {GOAL_ACK_MS:g}, no skipped "
        f"ticks, in every run): {'met' if all(server_side) and server_side else 'NOT met'}"
    )
    print(
        f"  all goals (those, and p99 round trip < {GOAL_RTT_MS:g}, in every run): "
        f"{'met' if ok else 'NOT met'} (the first stage is an input's wait for its tick)",
        flush=True,
    )
    return ok, bool(server_side) and all(server_side)


def compare(n: int, runs: list[dict], ref_runs: list[dict]) -> None:
    """This code against the reference: medians (min-max) of both and the ratio of medians."""

    def both(r: dict) -> float | None:
        s, w = r.get("server_us_per_room_tick"), r.get("writer_us_per_room_tick")
        return None if s is None or w is None else s + w

    print(f"\nN={n}: this code / reference, medians (min-max) of {len(runs)} run(s) each")
    for label, f in [
        ("server + writer CPU µs per room-tick", both),
        ("server CPU µs per room-tick", lambda r: r.get("server_us_per_room_tick")),
        ("  of which in the kernel", lambda r: r.get("server_sys_us_per_room_tick")),
        ("writer CPU µs per room-tick", lambda r: r.get("writer_us_per_room_tick")),
        ("tick lateness p99 (ms)", lambda r: r["tick_lateness"]["p99_ms"]),
        ("ack latency p99 (ms)", lambda r: r["ack_latency"]["p99_ms"]),
        ("client round trip p99 (ms)", lambda r: r["rtt_p99_ms"]),
    ]:
        this, ref = _spread([f(r) for r in runs]), _spread([f(r) for r in ref_runs])
        ratio = f"{this[0] / ref[0]:.2f}" if this and ref and ref[0] else "-"
        print(f"  {label:<44} {_fmt(this):>22} {_fmt(ref):>22}   ratio {ratio}")


def round_trips(reports: list[dict]) -> dict:
    """The participants' round trips (send -> ack, send -> tick) over every client's samples."""
    acks = [x for r in reports for x in r["ack"]]
    effects = [x for r in reports for x in r["effect"]]
    return {
        "rtt_p50_ms": _ms(acks, 50),
        "rtt_p99_ms": _ms(acks, 99),
        "effect_p50_ms": _ms(effects, 50),
        "effect_p99_ms": _ms(effects, 99),
    }


def clients_and_reference(clients: list, reports: list[dict], ref: dict, loads: tuple) -> dict:
    """What the client processes counted, the idle timer's reference and the load averages."""
    return {
        "client_procs": len(clients),
        "inputs_sent": sum(r["sent"] for r in reports),
        "acks_received": sum(len(r["ack"]) for r in reports),
        "client_errors": sum(r["errors"] for r in reports),
        "client_closed": sum(r["closed"] for r in reports),
        "reference_p50_ms": round(ref["p50_ms"], 2),
        "reference_p99_ms": round(ref["p99_ms"], 2),
        "load_average": tuple(round(x, 2) for x in loads),
    }


def _x(v, k):
    return None if v is None else v * k


STAGE_LABELS = {
    "input_wait": "stage: input waits for its tick (per input)",
    "room_step": "stage: room step (per room-tick)",
    "handoff": "stage: hand-off to the writer",
    "wait": "stage: wait for the transaction",
    "commit": "stage: statements",
    "sync": "stage: sync (COMMIT)",
    "reply": "stage: reply to the event loop",
    "ack_send": "stage: ack send (outbox -> socket)",
}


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
    parser.add_argument(
        "--profile", default=None, help="sample the server with py-spy, write FILE.N.txt"
    )
    parser.add_argument(
        "--cprofile", default=None,
        help="run the server under cProfile, write FILE.this.N (FILE.ref.N for --reference)",
    )  # fmt: skip
    parser.add_argument(
        "--reference", type=Path, default=None,
        help="a checkout of other code with its own .venv (git worktree add DIR COMMIT): each "
        "repeat runs it too, alternating which goes first, and the ratios are printed",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print raw results as JSON lines")
    parser.add_argument(
        "--mixed", action="store_true", help="add study page submissions and grounding fits"
    )
    parser.add_argument(
        "--mixed-rate", type=float, default=2.0, help="fits and newcomers per second (--mixed)"
    )
    parser.add_argument(
        "--clients", type=int, default=2, help="client processes sharing the N participants"
    )
    parser.add_argument(
        "--disk-sync-ms", type=float, default=0.0,
        help="emulate a slower disk: the writer sleeps this long after every commit (bench only)",
    )  # fmt: skip
    parser.add_argument(
        "--commit-interval-ms", type=float, default=0.0,
        help="the writer's least time between the starts of two commits (0: as soon as "
        "something waits)",
    )  # fmt: skip
    parser.add_argument(
        "--wal-checkpoint", choices=("thread", "sqlite"), default="thread",
        help="WAL checkpoints in a thread of the writer process, or SQLite's own in the commits",
    )  # fmt: skip
    parser.add_argument(
        "--watchers", type=int, default=0,
        help="K experimenters watching the console's monitor and one live trial each",
    )  # fmt: skip
    parser.add_argument(
        "--db", default=None,
        help="database: a SQLAlchemy URL (postgresql+psycopg://...), or 'postgresql' for a "
        "throwaway cluster started by the bench (default: a new SQLite file per run)",
    )  # fmt: skip
    parser.add_argument(
        "--server-cpus", type=parse_cpus, default=None,
        help="pin the server, its writer and fit worker to these CPUs (e.g. 0)",
    )  # fmt: skip
    parser.add_argument(
        "--client-cpus", type=parse_cpus, default=None,
        help="pin this process and what it starts (clients, reference, PostgreSQL) to these CPUs",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if args.client_cpus is not None:  # before anything starts: every child inherits it
        os.sched_setaffinity(0, args.client_cpus)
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
    print(
        f"machine: {os.cpu_count()} cpus, {psutil.virtual_memory().total / 2**30:.0f} GiB, "
        f"database {db}, "
        f"load average {os.getloadavg()}; synchronous={args.synchronous}, "
        f"disk sync +{args.disk_sync_ms:g} ms (emulated), WAL checkpoints: {args.wal_checkpoint}, "
        f"{args.clients} client process(es), nice {args.nice}, {args.seconds:g} s per run, "
        f"server CPUs {args.server_cpus or 'any'}, client CPUs {args.client_cpus or 'any'}"
    )
    if args.reference is not None:
        ref_commit = subprocess.run(
            ["git", "-C", str(args.reference), "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True, check=False,
        ).stdout.strip()  # fmt: skip
        print(f"reference: {args.reference} at {ref_commit or '?'}")
    best = best_server = None
    for n in ns:
        runs, ref_runs = [], []
        for k in range(args.repeat):
            if args.reference is None:
                runs.append(run_one(n, args))
                continue
            first_ref = k % 2 == 1  # this code first, then the reference first, ...
            if first_ref:
                ref_runs.append(run_one(n, args, args.reference, "ref"))
            runs.append(run_one(n, args))
            if not first_ref:
                ref_runs.append(run_one(n, args, args.reference, "ref"))
        if ref_runs:
            print(f"\n=== reference {args.reference} ===")
            report(n, ref_runs)
            print(f"\n=== this code ({REPO}) ===")
        for r in runs:
            if args.json:
                print(json.dumps(r))
            if r.get("study"):
                print(f"      study traffic N={n}: {r['study']}")
            if r.get("watchers"):
                print(f"      console watchers N={n}: {r['watchers']}")
            if r.get("profile"):
                print(f"      profile N={n} (inclusive % of samples): {r['profile']}")
        ok, server_ok = report(n, runs)
        if ref_runs:
            compare(n, runs, ref_runs)
        if ok:
            best = n
        if server_ok:
            best_server = n
    print(
        f"\nlargest N meeting every goal in every run (p99 tick lateness < {GOAL_MS:g} ms, "
        f"p99 ack < {GOAL_ACK_MS:g} ms, p99 client round trip < {GOAL_RTT_MS:g} ms): {best}"
    )
    print(
        f"largest N meeting the server goals in every run (p99 tick lateness < {GOAL_MS:g} ms, "
        f"p99 ack < {GOAL_ACK_MS:g} ms, no skipped ticks): {best_server}"
    )
    print(
        "(ref = p99 lateness of an idle asyncio 10 ms timer in another process at the same "
        "moment; CPU in % of one core; stages per write set unless noted)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
