"""CPU cost of one room-tick in the live server, without sockets (noise-robust).

Runs a LiveManager in process with N rooms on a temporary SQLite file, each attached to a
null connection (messages are built and queued, not sent), injects participant inputs as
Poisson streams (0.5/s per room) through the same ``handle_text`` path as the websocket, and
reports process CPU time per room-tick (all threads: stepping, views, patches, JSON, the
hand-off to the writer) and the writer process's own CPU per room-tick (its statements and
commits), next to a reference measured in the same run: the bare engine (``game.step()`` +
``human_view()``) on the same seeds. CPU time is far less sensitive to a busy machine than
latency, so this is the figure to compare changes with.

    .venv/bin/python bench/step_cost.py --trials 200 --seconds 10 [--profile out.prof]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from app.data.db import make_engine, upgrade  # noqa: E402
from app.live.manager import LiveManager  # noqa: E402
from app.live.settings import LiveSettings  # noqa: E402
from bench.load import random_input  # noqa: E402


class NullConnection:
    closed = False

    def __init__(self) -> None:
        self.sent = 0

    def send(self, text: str, tick_start: float | None = None) -> None:
        self.sent += 1

    def close(self, code: int = 1000) -> None:
        pass


async def run(n: int, seconds: float, rate: float, commit_interval: float = 0.0) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="sartrust-cost-"))
    url = f"sqlite:///{tmp / 'cost.sqlite'}"
    upgrade(url)
    live = LiveSettings(demo_max_trials=n + 1, pause_limit=3600, commit_interval=commit_interval)
    manager = LiveManager(engine=make_engine(url), live=live)
    await manager.start()
    rooms = [await manager.trials.create_trial(seed=i) for i in range(n)]
    conns = [NullConnection() for _ in rooms]
    for room, conn in zip(rooms, conns, strict=True):
        room.attach(conn)  # type: ignore[arg-type]
    rng = random.Random(0)
    stop = asyncio.Event()

    async def feed(room, conn) -> None:
        seq = 0
        while not stop.is_set():
            await asyncio.sleep(rng.expovariate(rate))
            seq += 1
            msg = {"v": 1, "type": "input", "seq": seq, "input": random_input(rng)}
            room.handle_text(conn, json.dumps(msg))

    feeders = [asyncio.create_task(feed(r, c)) for r, c in zip(rooms, conns, strict=True)]
    await asyncio.sleep(2.0)
    ticks0 = sum(r.game.tick for r in rooms)
    writer = manager.writer
    commits0 = manager.metrics.write_seconds.count
    cpu0, wall0, w0 = time.process_time(), time.perf_counter(), _writer_cpu(writer)
    await asyncio.sleep(seconds)
    cpu1, wall1, w1 = time.process_time(), time.perf_counter(), _writer_cpu(writer)
    commits = manager.metrics.write_seconds.count - commits0
    waited = manager.metrics.wait.summary()
    ticks1 = sum(r.game.tick for r in rooms)
    stop.set()
    for f in feeders:
        f.cancel()
    await manager.stop()
    room_ticks = ticks1 - ticks0
    return {
        "room_ticks": room_ticks,
        "cpu_us_per_room_tick": 1e6 * (cpu1 - cpu0) / max(room_ticks, 1),
        "cpu_pct": 100 * (cpu1 - cpu0) / (wall1 - wall0),
        "writer_us_per_room_tick": (
            None if w0 is None or w1 is None else 1e6 * (w1 - w0) / max(room_ticks, 1)
        ),
        "ticks_per_s_per_room": room_ticks / n / (wall1 - wall0),
        "commits_per_s": commits / (wall1 - wall0),
        "commit_wait_p99_ms": waited["p99_ms"],
    }


def _writer_cpu(writer: object) -> float | None:
    """CPU seconds (user + system) of the writer process so far (None: no such process)."""
    proc = getattr(writer, "_proc", None)
    if proc is None or proc.pid is None:
        return None
    try:
        with open(f"/proc/{proc.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def engine_reference(n: int, ticks: int = 300) -> float:
    """CPU µs of the bare engine per tick: ``step()`` + ``human_view()``."""
    from app.game.engine import Game
    from app.game.scenario import generate_scenario
    from app.game.settings import GameSettings

    s = GameSettings()
    games = [Game(generate_scenario(i, s), s, {"R1": 0.9, "R2": 0.1}, i) for i in range(n)]
    t0 = time.process_time()
    for _ in range(ticks):
        for g in games:
            g.step()
            g.human_view()
    return 1e6 * (time.process_time() - t0) / (ticks * n)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=0.5)
    parser.add_argument("--profile", default=None, help="write a cProfile here")
    parser.add_argument(
        "--commit-interval",
        type=float,
        default=0.0,
        help="the writer's least time between the starts of two commits (s)",
    )
    args = parser.parse_args(argv)
    if args.profile:
        import cProfile

        prof = cProfile.Profile()
        result = prof.runcall(
            asyncio.run, run(args.trials, args.seconds, args.rate, args.commit_interval)
        )
        prof.dump_stats(args.profile)
    else:
        result = asyncio.run(run(args.trials, args.seconds, args.rate, args.commit_interval))
    ref = engine_reference(min(args.trials, 50))
    per = result["cpu_us_per_room_tick"]
    w = result["writer_us_per_room_tick"]
    writer = "" if w is None else f" + writer process {w:.1f} µs = {per + w:.1f} µs"
    print(
        f"N={args.trials}: {per:.1f} µs CPU per room-tick (all threads){writer}, "
        f"{result['cpu_pct']:.0f}% of one core, "
        f"{result['ticks_per_s_per_room']:.2f} ticks/s per room, "
        f"{result['commits_per_s']:.0f} commits/s (a write set's wait for its commit p99 "
        f"{result['commit_wait_p99_ms']} ms); "
        f"reference engine step+view {ref:.0f} µs -> ratio {per / ref:.2f}; "
        f"projected one-core load at 500 trials x 10 Hz: {per * 5000 / 1e4:.0f}%"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
