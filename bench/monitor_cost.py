"""What the console's live monitor costs the live server: ``bench/load.py`` with and without K
watchers, interleaved in one run.

Each repeat runs the load twice on fresh servers, first without watchers, then with K (the
order alternates between repeats, so a change in the machine's load hits both alike), and the
table gives medians with [min, max] over the repeats and the ratio with / without.

    .venv/bin/python bench/monitor_cost.py --trials 200 --seconds 20 --repeat 3 --watchers 5

Extra arguments go to ``bench/load.py`` unchanged (e.g. ``--nice -10``).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import statistics
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench import load  # noqa: E402

#: (label, path in a load result)
FIGURES = (
    ("tick lateness p50 ms", ("tick_lateness", "p50_ms")),
    ("tick lateness p99 ms", ("tick_lateness", "p99_ms")),
    ("ack latency p50 ms", ("ack_latency", "p50_ms")),
    ("ack latency p99 ms", ("ack_latency", "p99_ms")),
    ("client rtt p99 ms", ("rtt_p99_ms",)),
    ("event-loop lag p99 ms", ("loop_lag", "p99_ms")),
    ("server cpu %", ("server_cpu_pct",)),
    ("reference p99 ms", ("reference_p99_ms",)),
)


def _get(result: dict, path: tuple[str, ...]) -> float | None:
    value: object = result
    for key in path:
        if not isinstance(value, dict):
            return None
        value = value.get(key)
    return float(value) if isinstance(value, int | float) else None


def run_load(trials: int, watchers: int, seconds: float, extra: list[str]) -> dict:
    """One ``bench/load.py`` run (its JSON line), its own table kept out of our output."""
    argv = ["--trials", str(trials), "--seconds", str(seconds), "--json", *extra]
    if watchers:
        argv += ["--watchers", str(watchers)]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        load.main(argv)
    lines = [line for line in out.getvalue().splitlines() if line.startswith("{")]
    return json.loads(lines[-1])


def _cell(values: list[float]) -> str:
    if not values:
        return "n/a"
    return f"{statistics.median(values):8.2f} [{min(values):.2f}, {max(values):.2f}]"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--watchers", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--repeat", type=int, default=3)
    args, extra = parser.parse_known_args(argv)
    print(f"machine: {os.cpu_count()} cpus, load average {os.getloadavg()}", flush=True)
    runs: dict[int, list[dict]] = {0: [], args.watchers: []}
    for i in range(args.repeat):
        order = (0, args.watchers) if i % 2 == 0 else (args.watchers, 0)
        for k in order:
            try:
                result = run_load(args.trials, k, args.seconds, extra)
            except (TimeoutError, RuntimeError) as exc:  # a server that did not start in time
                print(f"  run {i + 1} watchers={k}: failed ({exc}); once more", flush=True)
                result = run_load(args.trials, k, args.seconds, extra)
            runs[k].append(result)
            print(
                f"  run {i + 1} watchers={k}: tick p99 {_get(result, FIGURES[1][1])} ms, "
                f"ack p99 {_get(result, FIGURES[3][1])} ms, load {os.getloadavg()}",
                flush=True,
            )
            if result.get("watchers"):
                print(f"      {result['watchers']}", flush=True)
    print(f"\nN = {args.trials} trials, {args.seconds:g} s measured, {args.repeat} repeats")
    print(f"{'':24} {'no watchers':>26} {f'{args.watchers} watchers':>26} {'ratio':>6}")
    for label, path in FIGURES:
        without = [v for r in runs[0] if (v := _get(r, path)) is not None]
        with_ = [v for r in runs[args.watchers] if (v := _get(r, path)) is not None]
        ratio = (
            statistics.median(with_) / statistics.median(without)
            if without and with_ and statistics.median(without) > 0
            else float("nan")
        )
        print(f"{label:24} {_cell(without):>26} {_cell(with_):>26} {ratio:6.2f}")
    gaps = [r["watchers"] for r in runs[args.watchers] if r.get("watchers")]
    if gaps:
        for key in ("monitor_gap_max_s", "trial_gap_max_s", "monitor_gap_p50_s"):
            values = [g[key] for g in gaps if key in g]
            print(f"{key:24} {_cell(values):>26}")
    print(f"load average at the end {os.getloadavg()} (2 cores shared with other work)")
    print("(medians [min, max] over the repeats; reference = an idle 10 ms asyncio timer in")
    print(" another process at the same moment: the machine's own scheduling noise)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
