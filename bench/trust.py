"""Benchmarks of the trust core (SPEC §3), printed as medians with ratios measured in the same run.

1. the whole `sartrust fit` process on an events CSV, against a whole process that loads the
   prebuilt (interval × dyad) rows (a .npz) and fits statsmodels' Poisson GLM with exposure;
2. fit time (design + Newton) at 10³, 10⁴ and 10⁵ events, in process, with time per event;
3. one live window update with about 10 events (10 × TrustFilter.add + end_window), median
   over 1,000 updates; and end_window alone;
4. a live window of the study's loop (app.autonomy.loop.AutonomyLoop, trust-preserved SA: the
   window's events and outcomes handed over, the filter's window closed, the strategy's
   decision) for the paper's filter and for trust-dynamics, with constant gains and with the
   experience extension (κ > 0: a gain, hence a kernel, per outcome; "cold": its kernel cache
   emptied before every window, as for the first person a server sees; otherwise the cache is
   warm from the earlier trials, as for the people after them — each trial restarts after 100
   windows), interleaved on the same load: medians with the [min, max] of the rounds' medians,
   ratios to the paper's loop; and with the idle drain (each robot seen idle in two stretches
   of the window: two drains each, `loop.add(events, outcomes, exposures)`).

Run: .venv/bin/python bench/trust.py [--quick]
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

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.trust.design import build_design  # noqa: E402
from app.trust.events import RelationalEvent  # noqa: E402
from app.trust.filter import TrustFilter  # noqa: E402
from app.trust.fit import fit_brem  # noqa: E402
from app.trust.io import write_logs  # noqa: E402
from app.trust.simulate import simulate_trial  # noqa: E402

THETA = np.array([-1.0, -1.3, 0.02, -0.05, 0.02, -1.0])

GLM_SCRIPT = """
import sys
import numpy as np
import statsmodels.api as sm
rows = np.load(sys.argv[1])
fit = sm.GLM(rows["y"], rows["X"], family=sm.families.Poisson(), exposure=rows["exposure"]).fit()
print(fit.params.tolist())
"""


def simulate(n_events: int, seed: int = 1):
    """Trials of 300 s until the log holds at least `n_events` relational events."""
    rng = np.random.default_rng(seed)
    trials, trust, total, i = [], {}, 0, 0
    while total < n_events:
        i += 1
        g = {"R1": 0.9, "R2": 0.2} if i % 2 else {"R1": 0.1, "R2": 0.7}
        trial = simulate_trial(THETA, g, rng, trial=str(i), end=300.0)
        trials.append(trial)
        trust[trial.trial] = g
        total += len(trial.events)
    return trials, trust, total


def write_files(folder: Path, trials, trust):
    write_logs(folder, trials, trust)
    X, y, exposure = build_design(trials, trust).poisson_rows()
    np.savez(folder / "rows.npz", X=X, y=y, exposure=exposure)


def time_process(argv: list[str], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(argv, cwd=ROOT, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_processes(n_events: int, repeats: int) -> None:
    trials, trust, total = simulate(n_events)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_files(folder, trials, trust)
        ours = time_process(
            [
                sys.executable,
                "-m",
                "app.cli",
                "fit",
                str(folder / "events.csv"),
                "--trials",
                str(folder / "trials.csv"),
                "--trust",
                str(folder / "trust.csv"),
            ],
            repeats,
        )
        (folder / "glm.py").write_text(GLM_SCRIPT)
        ref = time_process(
            [sys.executable, str(folder / "glm.py"), str(folder / "rows.npz")], repeats
        )
    print(f"1. whole process, {total} events (median of {repeats}):")
    print(f"   sartrust fit on events.csv           {ours * 1e3:9.1f} ms")
    print(f"   statsmodels GLM on prebuilt rows     {ref * 1e3:9.1f} ms")
    print(f"   ratio sartrust / statsmodels         {ours / ref:9.3f}   (goal < 1)")


def bench_scaling(sizes: list[int], repeats: int) -> None:
    print("2. fit in process (design + Newton), median of", repeats)
    for n in sizes:
        trials, trust, total = simulate(n, seed=n)
        t_design, t_fit = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            design = build_design(trials, trust)
            t1 = time.perf_counter()
            fit_brem(design)
            t2 = time.perf_counter()
            t_design.append(t1 - t0)
            t_fit.append(t2 - t1)
        d, f = statistics.median(t_design), statistics.median(t_fit)
        print(
            f"   {total:>7} events: design {d * 1e3:8.1f} ms, Newton {f * 1e3:7.1f} ms, "
            f"total {(d + f) * 1e3:8.1f} ms = {(d + f) / total * 1e6:5.2f} us/event"
        )


#: the (sender, receiver, type) cycle of a timed window's events: half of them robot messages
WINDOW_KINDS = (
    ("H", "R1", "inquire"),
    ("R1", "H", "report"),
    ("H", "R2", "instruct"),
    ("R2", "H", "comply"),
    ("H", "R1", "instruct"),
    ("R1", "H", "refuse"),
)


#: the parameter points of part 3's averaged filter (sartrust validate --parameter-points 8)
MIXTURE_POINTS = 8


def _live_windows(
    filt, n_updates: int, outcomes: bool, t: float, seed: int
) -> tuple[list[float], list[float], float]:
    """Time `n_updates` windows of 10 events (half of them robot messages, i.e. outcomes)."""
    from app.trust.outcomes import Outcome

    rng = np.random.default_rng(seed)
    kinds = WINDOW_KINDS
    full, update = [], []
    for _ in range(n_updates):
        times = np.sort(rng.uniform(t, t + 10.0, size=10))
        events = [RelationalEvent(float(s), *kinds[rng.integers(len(kinds))]) for s in times]
        seen = Outcome(float(times[-1]), "R1", "success") if outcomes else None
        t0 = time.perf_counter()
        for e in events:
            filt.add(e)
        if seen is not None:
            filt.add_outcome(seen)
        t1 = time.perf_counter()
        filt.end_window(t + 10.0)
        t2 = time.perf_counter()
        full.append(t2 - t0)
        update.append(t2 - t1)
        t += 10.0
    return full, update, t


def bench_live(n_updates: int) -> None:
    from app.trust.dynamics import DynamicsFilter, DynamicsMixture, DynamicsParams

    paper = TrustFilter(THETA, ("R1", "R2"))
    paper.start_trial("live", 0.0)
    dynamics = DynamicsFilter(DynamicsParams(), ("R1", "R2"))
    dynamics.start_trial("live", 0.0, {"R1": 0.7, "R2": 0.4})
    # the same averaged over MIXTURE_POINTS parameter points (DynamicsMixture; points that
    # differ in their gains and relaxation, as draws from a fit's Laplace approximation do)
    rng = np.random.default_rng(0)
    base = DynamicsParams()
    points = [
        base.replace(
            gains={k: a * float(rng.uniform(0.7, 1.3)) for k, a in base.gains.items()},
            relax_time=base.relax_time * float(rng.uniform(0.7, 1.3)),
        )
        for _ in range(MIXTURE_POINTS)
    ]
    mixture = DynamicsMixture(points, ("R1", "R2"))
    mixture.start_trial("live", 0.0, {"R1": 0.7, "R2": 0.4})
    # interleaved rounds, so that all see the same load
    p_full, p_upd, d_full, d_upd, m_full = [], [], [], [], []
    tp = td = tm = 0.0
    for k in range(5):
        f, u, tp = _live_windows(paper, n_updates // 5, False, tp, k)
        p_full += f
        p_upd += u
        f, u, td = _live_windows(dynamics, n_updates // 5, True, td, k)
        d_full += f
        d_upd += u
        f, _, tm = _live_windows(mixture, n_updates // 5, True, tm, k)
        m_full += f
    med = statistics.median
    print(f"3. live window (10 events), median of {len(p_full)}:")
    print(
        f"   li-zhang-2024: 10 x add + end_window     {med(p_full) * 1e3:9.4f} ms   (goal < 0.2 ms)"
    )
    print(f"   li-zhang-2024: end_window alone          {med(p_upd) * 1e3:9.4f} ms")
    print(
        f"   trust-dynamics: 10 x add (5 robot messages) + 1 seen outcome + end_window "
        f"{med(d_full) * 1e3:9.4f} ms   (goal < 0.2 ms)"
    )
    print(f"   trust-dynamics: end_window alone         {med(d_upd) * 1e3:9.4f} ms")
    print(
        f"   ratio trust-dynamics / li-zhang-2024 (whole window) {med(d_full) / med(p_full):6.2f}"
    )
    print(
        f"   trust-dynamics over {MIXTURE_POINTS} parameter points (DynamicsMixture), the same "
        f"window {med(m_full) * 1e3:9.4f} ms   (ratio to one point {med(m_full) / med(d_full):.2f})"
    )
    print(f"   load average {os.getloadavg()[0]:.1f}")


def _loop_windows(
    loop, n: int, t: float, seed: int, cold: bool = False, idle: bool = False
) -> tuple[list[float], float]:
    """Time `n` windows of the loop: 10 events (half robot messages) and one seen success;
    with `idle`, each robot also seen idle for 2 s in two stretches (two drains each)."""
    from app.trust.outcomes import Exposure, Outcome

    rng = np.random.default_rng(seed)
    kinds = WINDOW_KINDS
    out = []
    for _ in range(n):
        times = np.sort(rng.uniform(t, t + 10.0, size=10))
        events = [RelationalEvent(float(s), *kinds[rng.integers(len(kinds))]) for s in times]
        seen = [Outcome(float(times[-1]), "R2", "success")]
        exposures = (
            [Exposure(float(times[k]), r, 1.0) for k in (2, 7) for r in ("R1", "R2")]
            if idle
            else []
        )
        if cold:  # the experience kernels' cache emptied: every gain's kernel built anew
            from app.trust.dynamics import _jump_kernel_t

            _jump_kernel_t.cache_clear()
        t0 = time.perf_counter()
        loop.add(events, seen, exposures)
        loop.close_window(t + 10.0)
        out.append(time.perf_counter() - t0)
        t += 10.0
    return out, t


def bench_loop(n_windows: int, rounds: int = 5) -> None:
    from app.autonomy.loop import AutonomyLoop
    from app.study.protocol import AutonomySettings, TrustModelSettings
    from app.trust.dynamics import DynamicsParams

    reported = {"R1": 0.7, "R2": 0.4}
    theta = dict(zip(("baseline_inquire", "baseline_instruct", "inertia", "reciprocity",
                      "command", "trust"), THETA.tolist(), strict=True))  # fmt: skip
    cases = {
        "li-zhang-2024": (TrustModelSettings(), None),
        "trust-dynamics": (TrustModelSettings(model="trust-dynamics"), DynamicsParams()),
        "trust-dynamics, experience": (
            TrustModelSettings(model="trust-dynamics"),
            DynamicsParams(experience=0.07, experience_memory=0.95),
        ),
        "trust-dynamics, experience, cold": (
            TrustModelSettings(model="trust-dynamics"),
            DynamicsParams(experience=0.07, experience_memory=0.95),
        ),
        "trust-dynamics, idle drain": (
            TrustModelSettings(model="trust-dynamics"),
            DynamicsParams(drain=0.15),
        ),
    }

    def make(name: str):
        ts, params = cases[name]
        return AutonomyLoop(
            strategy="trust_preserved",
            theta=theta,
            reported=reported,
            trust_settings=ts,
            autonomy_settings=AutonomySettings(),
            dynamics=params.to_dict() if params is not None else None,
        )

    loops = {name: make(name) for name in cases}
    clock = dict.fromkeys(cases, 0.0)
    per_round: dict[str, list[float]] = {name: [] for name in cases}
    every: dict[str, list[float]] = {name: [] for name in cases}
    load = [os.getloadavg()[0]]
    for k in range(rounds):  # interleaved: every loop sees the same load
        for name in cases:
            if clock[name] > 1000.0:  # a fresh trial now and then (the statistics' memory)
                loops[name], clock[name] = make(name), 0.0
            times, clock[name] = _loop_windows(
                loops[name],
                n_windows // rounds,
                clock[name],
                k,
                cold=name.endswith("cold"),
                idle=name.endswith("drain"),
            )
            per_round[name].append(statistics.median(times))
            every[name] += times
        load.append(os.getloadavg()[0])
    med = statistics.median
    ref = med(every["li-zhang-2024"])
    print("4. a live window of the study loop (10 events, 1 seen outcome, trust-preserved SA),")
    print(
        f"   median of {len(every['li-zhang-2024'])} windows [min, max of {rounds} rounds' medians]:"
    )
    for name in cases:
        m = med(every[name])
        lo, hi = min(per_round[name]), max(per_round[name])
        goal = "" if name == "li-zhang-2024" else "   (goal < 0.2 ms)"
        print(
            f"   {name:<28} {m * 1e3:8.4f} ms [{lo * 1e3:.4f}, {hi * 1e3:.4f}]"
            f"   ratio {m / ref:5.2f}{goal}"
        )
    print(f"   load average (1 min) during the rounds: {min(load):.1f}-{max(load):.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller sizes, fewer repeats")
    parser.add_argument("--live", action="store_true", help="only the live parts (3 and 4)")
    args = parser.parse_args()
    if args.live:
        bench_live(1_000)
        bench_loop(2_000)
    elif args.quick:
        bench_processes(3_000, 3)
        bench_scaling([1_000, 10_000], 3)
        bench_live(1_000)
        bench_loop(1_000)
    else:
        bench_processes(10_000, 7)
        bench_scaling([1_000, 10_000, 100_000], 5)
        bench_live(1_000)
        bench_loop(2_000)


if __name__ == "__main__":
    main()
