"""``sartrust power``: how often a design shows each SPEC §5 effect, by sample size.

For every size N and each of K studies, `sartrust simulate`'s path runs N synthetic
participants into a fresh SQLite file, and `sartrust analyze`'s own analysis
(`app.analysis.study.analyse` on `app.analysis.data.from_database`) tests it. Power is the share
of the K studies in which a test has p < alpha; with it the mean effect, always second condition
minus first (the paired t's d_z; for the other tests the difference of the condition means),
and the share of studies whose effect points the same way as the mean. The tests are those `sartrust analyze`
reports: per measure the two-sample t (the paper's), the paired t with d_z, Wilcoxon for the
questionnaire items, and the binomial test of the preference.

    sartrust power --participants 8,16,32,64 --studies K [--protocol FILE] [--seed S]
                   [--jobs J] [--out DIR] [--trust-source filter|latent|constant[:G]]

writes DIR/power.csv, DIR/power.json, DIR/power.md and DIR/power.png (power against N, one
line per paired t and the preference) after every study (`complete` says whether all ran), and
prints the table as Markdown at the end.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

ALPHA = 0.05


def one_study(args: tuple[Any, ...]) -> list[dict[str, Any]]:
    """Simulate one study of `n` participants with `seed` (and a trust source) and return its
    test results: `args` is (protocol, n, seed) or (protocol, n, seed, trust_source)."""
    protocol, n, seed, *rest = args
    trust_source = rest[0] if rest else "filter"
    from app.analysis.data import from_database
    from app.analysis.study import analyse
    from app.simulation.study import simulate_study

    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'power.sqlite'}"
        simulate_study(protocol, url, n, seed=seed, trust_source=trust_source)
        results = analyse(from_database(url, study=protocol.name))
    out = []
    for t in [*results.tests, results.preference]:
        if t.term not in ("", "condition"):
            continue  # the GEE's period, game and order terms: not a condition effect
        diff = t.mean_b - t.mean_a if t.mean_a is not None and t.mean_b is not None else None
        if t.test == "GEE":  # already second condition vs first: log odds ratio or difference
            effect = (
                None
                if t.effect is None
                else (math.log(t.effect) if t.effect_name == "odds ratio" else t.effect)
            )
        else:  # analyze's d_z, d and r_rb are first - second
            effect = -t.effect if t.effect is not None else diff
        out.append(
            {
                "measure": t.measure,
                "test": t.test,
                "a": t.condition_a,
                "b": t.condition_b,
                "n": t.n,
                "p": t.p,
                "statistic": t.statistic,
                # second condition minus first throughout
                "effect": effect,
            }
        )
    return out


def power_table(
    results: dict[int, list[list[dict[str, Any]]]], alpha: float = ALPHA
) -> list[dict[str, Any]]:
    """One row per (measure, test, N): power, mean effect, same-sign share."""
    rows: list[dict[str, Any]] = []
    for n in sorted(results):
        studies = results[n]
        cells: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
        for study in studies:
            for t in study:
                cells[(t["measure"], t["test"])].append(t)
        for (measure, test), ts in cells.items():
            ps = [t["p"] for t in ts if t["p"] is not None and math.isfinite(t["p"])]
            effects = [t["effect"] for t in ts if t["effect"] is not None]
            mean = sum(effects) / len(effects) if effects else None
            same = (
                sum(1 for e in effects if (e > 0) == (mean > 0)) / len(effects)
                if effects and mean
                else None
            )
            rows.append(
                {
                    "measure": measure,
                    "test": test,
                    "participants": n,
                    "studies": len(studies),
                    "tested": len(ps),
                    "power": sum(1 for p in ps if p < alpha) / len(studies),
                    "mean_effect": mean,
                    "same_sign": same,
                    "conditions": f"{ts[0]['a']} vs {ts[0]['b']}",
                }
            )
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    sizes = sorted({r["participants"] for r in rows})
    keys = sorted({(r["measure"], r["test"]) for r in rows}, key=_order)
    by = {(r["measure"], r["test"], r["participants"]): r for r in rows}
    head = "| measure | test | " + " | ".join(f"power N={n}" for n in sizes)
    head += " | " + " | ".join(f"effect N={n}" for n in sizes) + " |"
    lines = [head, "|" + "---|" * (2 + 2 * len(sizes))]
    for measure, test in keys:
        cells = [by.get((measure, test, n)) for n in sizes]
        power = [f"{c['power']:.2f}" if c else "" for c in cells]
        effect = [_fmt(c["mean_effect"]) if c else "" for c in cells]
        lines.append(f"| {measure} | {test} | " + " | ".join(power + effect) + " |")
    return "\n".join(lines)


def _order(key: tuple[str, str]) -> tuple[int, str, str]:
    first = ("success_rate", "duration", "commands")
    measure, test = key
    return (first.index(measure) if measure in first else 3, measure, test)


def _fmt(x: float | None) -> str:
    return "" if x is None else f"{x:+.2f}"


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    keys = sorted(
        {(r["measure"], r["test"]) for r in rows if r["test"] in ("paired t", "binomial")},
        key=_order,
    )
    for measure, test in keys:
        pts = sorted(
            (r["participants"], r["power"])
            for r in rows
            if (r["measure"], r["test"]) == (measure, test)
        )
        ax.plot(*zip(*pts, strict=True), marker="o", label=f"{measure} ({test})")
    ax.axhline(0.8, color="grey", linestyle="--", linewidth=0.8)
    ax.set_xlabel("participants")
    ax.set_ylabel(f"power (share of studies with p < {ALPHA})")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1, 0.5))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def build_parser(command: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=f"sartrust {command}", description="power of the SPEC §5 tests by sample size"
    )
    parser.add_argument("--participants", required=True, help="sizes, e.g. 8,16,32,64")
    parser.add_argument("--studies", type=int, required=True, help="studies per size (K)")
    parser.add_argument("--protocol", default=None, help="protocol (default: the simulation one)")
    parser.add_argument("--seed", type=int, default=0, help="first study's seed")
    parser.add_argument("--jobs", type=int, default=1, help="studies at once (processes)")
    parser.add_argument("--out", default="power", help="folder for power.csv/.json/.png")
    parser.add_argument("--alpha", type=float, default=ALPHA)
    from app.simulation.cli import add_trust_source

    add_trust_source(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    from app.simulation.cli import SIM_PROTOCOL
    from app.simulation.progress import Progress
    from app.simulation.study import parse_trust_source
    from app.study.protocol import ProtocolError, load_protocol

    try:
        parse_trust_source(args.trust_source)
    except ValueError as exc:
        print(f"sartrust power: --trust-source: {exc}", file=sys.stderr)
        return 2
    try:
        sizes = sorted({int(x) for x in args.participants.split(",") if x.strip()})
    except ValueError:
        print("sartrust power: --participants takes sizes like 8,16,32", file=sys.stderr)
        return 2
    if not sizes or min(sizes) < 2 or args.studies < 1 or args.jobs < 1:
        print("sartrust power: sizes >= 2, --studies >= 1, --jobs >= 1", file=sys.stderr)
        return 2
    if not 0 < args.alpha < 1:
        print("sartrust power: --alpha must be in (0, 1)", file=sys.stderr)
        return 2
    try:
        protocol = load_protocol(args.protocol if args.protocol is not None else SIM_PROTOCOL)
    except ProtocolError as exc:
        print(f"sartrust power: {exc}", file=sys.stderr)
        return 2
    # sizes interleaved, so that an interrupted run has studies of every size
    jobs = [
        (protocol, n, args.seed + 1000 * i + k, args.trust_source)
        for k in range(args.studies)
        for i, n in enumerate(sizes)
    ]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bar = Progress(len(jobs), "studies")
    results: dict[int, list[list[dict[str, Any]]]] = defaultdict(list)
    started = time.monotonic()

    def record(job: tuple[Any, ...], res: list[dict[str, Any]]) -> None:
        results[job[1]].append(res)
        bar.step(f"N={job[1]}")
        write(out, results, protocol.name, sizes, args, started, final=False)

    if args.jobs == 1:
        for job in jobs:
            record(job, one_study(job))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=args.jobs, mp_context=ctx) as pool:
            futures = {pool.submit(one_study, job): job for job in jobs}
            for fut in as_completed(futures):
                record(futures[fut], fut.result())
    rows = write(out, results, protocol.name, sizes, args, started, final=True)
    print(markdown(rows))
    print(
        f"\n{len(jobs)} studies in {time.monotonic() - started:.0f} s; files in {out}/",
        file=sys.stderr,
    )
    return 0


def write(
    out: Path,
    results: dict[int, list[list[dict[str, Any]]]],
    name: str,
    sizes: list[int],
    args: argparse.Namespace,
    started: float,
    *,
    final: bool,
) -> list[dict[str, Any]]:
    """power.csv, power.json (with `complete`), power.md and power.png of the studies so far."""
    rows = power_table(results, args.alpha)
    if not rows:
        return rows
    with open(out / "power.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    meta = {
        "protocol": name,
        "sizes": sizes,
        "studies": args.studies,
        "studies_done": {str(n): len(results.get(n, [])) for n in sizes},
        "complete": final,
        "seed": args.seed,
        "trust_source": args.trust_source,
        "alpha": args.alpha,
        "wall_seconds": round(time.monotonic() - started, 1),
        "rows": rows,
    }
    (out / "power.json").write_text(json.dumps(meta, indent=2))
    (out / "power.md").write_text(markdown(rows) + "\n")
    plot(rows, out / "power.png")
    return rows


__all__ = ["ALPHA", "build_parser", "markdown", "one_study", "power_table", "run"]
