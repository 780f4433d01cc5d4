"""Benchmark: synthetic participants per minute per core through `sartrust simulate`'s path.

Each repeat simulates `--participants` participants of the protocol (default: the simulation
protocol, li-zhang-2024-sim: 1-2 practice games and 12 main games each) with one process into a
fresh SQLite file, and measures the wall time and this process's CPU time (every thread of it:
the tick loop, the writer, the reader and the fits). Reported, as medians with [min, max]:

- participants per minute of wall time (one process, so per core when the machine is idle);
- participants per CPU-minute (per core, whatever the load);
- the 16-participant study time these imply (the goal: under 2 minutes on one core);
- for reference, in the same run: bare engine ticks per second (an empty 300 s trial stepped
  tick by tick), so figures from a loaded machine can be compared.

    .venv/bin/python bench/simulate.py [--participants 4] [--repeats 3] [--protocol FILE]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from app.game.engine import Game
from app.game.scenario import generate_scenario
from app.game.settings import DEFAULT_SETTINGS


def engine_ticks_per_second() -> float:
    game = Game(generate_scenario(1, DEFAULT_SETTINGS), DEFAULT_SETTINGS, {"R1": 0.5, "R2": 0.5}, 1)
    start = time.perf_counter()
    while game.outcome is None:
        game.step([])
    return game.tick / (time.perf_counter() - start)


def one(protocol, n: int, seed: int) -> tuple[float, float]:
    from app.simulation.study import simulate_study

    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'bench.sqlite'}"
        wall, cpu = time.perf_counter(), time.process_time()
        simulate_study(protocol, url, n, seed=seed)
        return time.perf_counter() - wall, time.process_time() - cpu


def summary(values: list[float]) -> str:
    return f"{statistics.median(values):8.2f}  [{min(values):.2f}, {max(values):.2f}]"


def main() -> None:
    from app.simulation.cli import SIM_PROTOCOL
    from app.study.protocol import load_protocol

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--protocol", default=str(SIM_PROTOCOL))
    args = parser.parse_args()
    protocol = load_protocol(args.protocol)
    per_wall, per_cpu, study16, ref = [], [], [], []
    for r in range(args.repeats):
        ref.append(engine_ticks_per_second())
        wall, cpu = one(protocol, args.participants, seed=r)
        per_wall.append(args.participants / wall * 60)
        per_cpu.append(args.participants / cpu * 60)
        study16.append(16 / (args.participants / wall))
        print(f"repeat {r + 1}: {wall:.1f} s wall, {cpu:.1f} s CPU", flush=True)
    load = os.getloadavg()
    print(f"\n{args.participants} participants x {args.repeats} repeats, protocol {protocol.name}")
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    print(f"participants / wall minute (1 process)  {summary(per_wall)}")
    print(f"participants / CPU minute               {summary(per_cpu)}")
    print(f"16-participant study, s (wall)          {summary(study16)}")
    print(f"reference: empty engine ticks / s       {summary(ref)}")


if __name__ == "__main__":
    main()
