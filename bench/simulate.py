"""Benchmark: `sartrust simulate` wall time, and synthetic participants per minute per core.

Each repeat runs the real command, `sartrust simulate --participants N --seed S --jobs 1
--quiet` (default: the simulation protocol li-zhang-2024-sim, 16 participants, seed 1: the
study docs/participants.md reports), in a child process into a fresh SQLite file, and measures
its wall time and its CPU time (user + system of the child: the tick loop, the writer and the
reader threads and the fits, start-up and migrations included). Every repeat is the same study
(the command is seeded), so the repeats differ only by the machine's load. Reported, as medians
with [min, max] over the repeats:

- the study's wall time (the goal for 16 participants: under 2 minutes on one core);
- participants per wall minute (one process: per core when the machine is idle) and per
  CPU minute (per core, whatever the load);
- for reference, in the same run: bare engine ticks per second (ten empty trials stepped
  tick by tick in this process, after one to warm up), so that figures from a loaded machine
  can be compared;
- the machine (cores, memory) and the load average before and after each repeat.

    .venv/bin/python bench/simulate.py [--participants 16] [--seed 1] [--repeats 3]
                                       [--protocol FILE]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.game.engine import Game  # noqa: E402
from app.game.scenario import generate_scenario  # noqa: E402
from app.game.settings import DEFAULT_SETTINGS  # noqa: E402


def _empty_game(seed: int) -> int:
    game = Game(
        generate_scenario(seed, DEFAULT_SETTINGS), DEFAULT_SETTINGS, {"R1": 0.5, "R2": 0.5}, seed
    )
    while game.outcome is None:
        game.step([])
    return game.tick


def engine_ticks_per_second(games: int = 10) -> float:
    """Ticks per second of `games` empty trials stepped to their end (after one to warm up)."""
    _empty_game(0)
    start = time.perf_counter()
    ticks = sum(_empty_game(seed) for seed in range(1, games + 1))
    return ticks / (time.perf_counter() - start)


def one(n: int, seed: int, protocol: str | None) -> tuple[float, float]:
    """(wall s, CPU s) of one `sartrust simulate` run in a child process."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "app.cli", "simulate", "--participants", str(n)]
        cmd += ["--seed", str(seed), "--jobs", "1", "--quiet"]
        cmd += ["--db", f"sqlite:///{Path(tmp) / 'bench.sqlite'}"]
        if protocol is not None:
            cmd += ["--protocol", protocol]
        start = time.perf_counter()
        child = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL)
        _, status, usage = os.wait4(child.pid, 0)
        wall = time.perf_counter() - start
        child.returncode = os.waitstatus_to_exitcode(status)
        if child.returncode != 0:
            raise SystemExit(f"sartrust simulate failed (exit {child.returncode})")
        return wall, usage.ru_utime + usage.ru_stime


def summary(values: list[float]) -> str:
    return f"{statistics.median(values):8.2f}  [{min(values):.2f}, {max(values):.2f}]"


def memory_gib() -> float:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError):
        return float("nan")


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=16)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--protocol", default=None, help="default: the simulation protocol")
    args = parser.parse_args()
    n = args.participants
    print(f"machine: {os.cpu_count()} cores, {memory_gib():.0f} GiB; load average {load()}")
    walls, cpus, ref, loads = [], [], [], []
    for r in range(args.repeats):
        ref.append(engine_ticks_per_second())
        before = load()
        wall, cpu = one(n, args.seed, args.protocol)
        walls.append(wall)
        cpus.append(cpu)
        loads.append(os.getloadavg()[0])
        print(
            f"repeat {r + 1}: {wall:.1f} s wall, {cpu:.1f} s CPU "
            f"(load average before {before}, after {load()})",
            flush=True,
        )
    print(
        f"\n`sartrust simulate --participants {n} --seed {args.seed}` x {args.repeats} "
        f"(protocol {args.protocol or 'li-zhang-2024-sim'})"
    )
    print(f"load average (1 min) after the repeats: {summary(loads)}")
    print(f"study wall time, s                      {summary(walls)}")
    print(f"study CPU time, s                       {summary(cpus)}")
    print(f"participants / wall minute (1 process)  {summary([n / w * 60 for w in walls])}")
    print(f"participants / CPU minute (per core)    {summary([n / c * 60 for c in cpus])}")
    print(f"reference: empty engine ticks / s       {summary(ref)}")


if __name__ == "__main__":
    main()
