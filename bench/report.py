"""Benchmark: `sartrust analyze` of a 16-person study (the goal: under 5 s).

The study is simulated once (`sartrust simulate --participants 16 --seed 1`, or `--db URL` of
an existing one) and exported once (`sartrust export`); then each repeat runs the real command
`sartrust analyze EXPORT --out DIR` in a fresh child process (imports, the tests, the GEEs, the
bootstrap, every figure as PNG, SVG and PDF, report.html) and measures its wall time and CPU
time (user + system of the child). For reference, in the same run and the same way: a child
that only imports what the command imports (`app.analysis.report`, statsmodels, matplotlib),
so that figures taken on a loaded machine can be compared (the ratio analyze / import).
Printed: medians with [min, max] over the repeats, the load average before and after.

    .venv/bin/python bench/report.py [--participants 16] [--seed 1] [--repeats 5] [--db URL]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SARTRUST = [sys.executable, "-m", "app.cli"]
IMPORTS = "import app.analysis.report, app.analysis.study, statsmodels.api, matplotlib.pyplot"


def timed(cmd: list[str]) -> tuple[float, float]:
    """(wall, cpu) seconds of a child process (cpu: user + system of that child)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def summary(xs: list[float]) -> str:
    return f"{statistics.median(xs):.2f} s [{min(xs):.2f}, {max(xs):.2f}]"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--participants", type=int, default=16)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--db", help="an existing study database (skips the simulation)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        url = args.db
        if url is None:
            url = f"sqlite:///{Path(tmp) / 'study.sqlite'}"
            print(f"simulating {args.participants} participants (seed {args.seed}) ...", flush=True)
            timed([*SARTRUST, "simulate", "--participants", str(args.participants), "--seed",
                   str(args.seed), "--db", url, "--quiet"])  # fmt: skip
        export = Path(tmp) / "export"
        timed([*SARTRUST, "export", "--db", url, "--out", str(export), "--quiet"])
        load_before = os.getloadavg()[0]
        walls, cpus, ref_walls, ref_cpus = [], [], [], []
        for n in range(args.repeats):
            w, c = timed([sys.executable, "-c", IMPORTS])
            ref_walls.append(w)
            ref_cpus.append(c)
            w, c = timed([*SARTRUST, "analyze", str(export), "--out", str(Path(tmp) / f"r{n}")])
            walls.append(w)
            cpus.append(c)
            print(f"repeat {n + 1}: analyze {w:.2f} s wall, {c:.2f} s cpu; imports alone "
                  f"{ref_walls[-1]:.2f} s", flush=True)  # fmt: skip
        load_after = os.getloadavg()[0]
    ratio = [w / r for w, r in zip(walls, ref_walls, strict=True)]
    print()
    print(f"machine: {os.cpu_count()} cores; load average {load_before:.1f} before, "
          f"{load_after:.1f} after")  # fmt: skip
    print(f"sartrust analyze ({args.participants} participants): wall {summary(walls)}, "
          f"cpu {summary(cpus)}")  # fmt: skip
    print(f"reference, imports only: wall {summary(ref_walls)}, cpu {summary(ref_cpus)}")
    print(f"ratio analyze / imports (wall): {statistics.median(ratio):.2f} "
          f"[{min(ratio):.2f}, {max(ratio):.2f}]")  # fmt: skip
    # the goal is the time the researcher waits (wall), which only an idle machine shows; the CPU
    # time (both cores: figures are drawn beside the tests) is the load-independent cross-check
    wall_met = statistics.median(walls) < 5.0
    idle = max(load_before, load_after) < 2.0
    print(f"goal (< 5 s wall, median): {'met' if wall_met else 'NOT met'}"
          f"{'' if idle else ' (the machine was busy: take the figure on an idle one)'}; "
          f"CPU median {statistics.median(cpus):.2f} s "
          f"({'under' if statistics.median(cpus) < 5.0 else 'over'} 5 s: on one core it would "
          f"take about that long)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
