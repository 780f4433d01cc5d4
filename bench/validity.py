"""The standing validity table of the trust filter: writes docs/validity.md and its plot.

For each generator (the BREM itself, the platform's synthetic participants, the renewal
generator, the threshold shape) at about 6, 12, 25 and 50 commands per trial, the filter in
each configuration and the three baselines on the same synthetic trials (see
app.validity.validation). Progress goes to stderr.

Run:  .venv/bin/python bench/validity.py                 # the table of docs/validity.md
      .venv/bin/python bench/validity.py --quick --out /tmp/v   # a small run (the tests use it)
      .venv/bin/python bench/validity.py --from-rows /tmp/v      # docs from a saved run
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.validity.generators import GENERATORS  # noqa: E402
from app.validity.metrics import Row, markdown_table  # noqa: E402
from app.validity.validation import (  # noqa: E402
    CellSpec,
    DynamicsConfig,
    FilterConfig,
    RecommendedConfig,
    run_cell,
    standard_configs,
)

RATES = (6, 12, 25, 50)
BEGIN = "<!-- validity-table:begin -->"
END = "<!-- validity-table:end -->"
#: the section of the models' run (--configs models): its own markers and plot
SECTIONS = {
    "all": (BEGIN, END, "validity.png"),
    "models": (
        "<!-- validity-models:begin -->",
        "<!-- validity-models:end -->",
        "validity-models.png",
    ),
    #: the limits' run: the models' configurations on the generators with an exact posterior
    "limits": (
        "<!-- validity-limits:begin -->",
        "<!-- validity-limits:end -->",
        "validity-limits.png",
    ),
}
SECTIONS["recommended"] = SECTIONS["models"]


def plot(rows: list[Row], path: Path) -> None:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    generators = sorted({r.generator for r in rows}, key=GENERATORS.index)
    methods = list(dict.fromkeys(r.method for r in rows))
    fig, axes = plt.subplots(2, len(generators), figsize=(4.2 * len(generators), 7), squeeze=False)
    for col, gen in enumerate(generators):
        for method in methods:
            mine = sorted(
                (r for r in rows if r.generator == gen and r.method == method),
                key=lambda r: r.commands,
            )
            if not mine:
                continue
            baseline = method.startswith(("constant", "count", "beta", "population"))
            style = "k:^" if method.startswith("limit") else "--s" if baseline else "-o"
            xs = [r.commands for r in mine]
            axes[0][col].plot(xs, [r.rmse for r in mine], style, label=method, ms=4)
            axes[1][col].plot(
                xs,
                [r.delay if not math.isnan(r.delay) else float("nan") for r in mine],
                style,
                ms=4,
            )
        axes[0][col].set_title(gen)
        for ax in (axes[0][col], axes[1][col]):
            ax.set_xscale("log")
            ax.set_xticks(list(RATES))
            ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
            ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        axes[0][col].set_ylabel("RMSE of the trust level")
        axes[1][col].set_ylabel("median delay of the detected drops, s")
        axes[1][col].set_xlabel("commands per trial (median)")
        axes[0][col].grid(alpha=0.3)
        axes[1][col].grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_docs(doc: Path, table: str, meta: str, section: str = "all") -> None:
    begin, end, _ = SECTIONS[section]
    text = doc.read_text(encoding="utf-8")
    if begin not in text or end not in text:
        raise SystemExit(f"{doc}: the markers {begin} / {end} are missing")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    doc.write_text(f"{head}{begin}\n{meta}\n\n{table}\n{end}{tail}", encoding="utf-8")


def docs_tables(rows: list[Row]) -> str:
    """One table per generator, in GENERATORS order."""
    parts = []
    for gen in GENERATORS:
        mine = [r for r in rows if r.generator == gen]
        if mine:
            parts.append(f"### {gen}\n\n{markdown_table(mine)}")
    return "\n\n".join(parts)


def from_rows(directories: list[Path], section: str = "all") -> int:
    """Write the docs table and plot from saved runs (their rows.json and table.md's headers)."""
    rows = [
        Row(**r)
        for d in directories
        for r in json.loads((d / "rows.json").read_text(encoding="utf-8"))
    ]
    meta = "\n\n".join(
        _no_paths((d / "table.md").read_text(encoding="utf-8").split("\n\n", 1)[0])
        for d in directories
    )
    plot(rows, ROOT / "docs" / SECTIONS[section][2])
    write_docs(ROOT / "docs" / "validity.md", docs_tables(rows), meta, section)
    return 0


def _no_paths(meta: str) -> str:
    """The header with the run's output directory named DIR (no local path in the docs)."""
    return re.sub(r"--out \S+?(`| )", r"--out DIR\1", meta)


def _one_cell(item) -> list[Row]:
    i, n, spec, configs = item
    return run_cell(
        spec, configs, log=lambda s: print(f"[{i}/{n}] {s}", file=sys.stderr, flush=True)
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a small run: 2 rates, 6 participants, a pilot of 10, the model's fits stopped at 8 "
        "iterations",
    )
    parser.add_argument("--participants", type=int, default=96)
    parser.add_argument("--trials", type=int, default=4, help="trials per participant (4)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1, help="cells run at a time (1)")
    parser.add_argument("--rates", default=",".join(map(str, RATES)))
    parser.add_argument("--generators", default=",".join(GENERATORS))
    parser.add_argument(
        "--out", metavar="DIR", help="write table.md, rows.json, validity.png here instead of docs/"
    )
    parser.add_argument(
        "--from-rows",
        metavar="DIR[,DIR...]",
        help="write docs/ from saved --out runs (their rows, in order; the first's header)",
    )
    parser.add_argument(
        "--configs",
        choices=("all", "models", "recommended"),
        default="all",
        help="all: every filter configuration and the trust-dynamics model | models: the "
        "paper's filter and the trust-dynamics model, also fitted at command weight 1, and the "
        "recommended model (the one the pilot's held-out reports choose) | recommended: the "
        "paper's filter, the trust-dynamics model and the recommended one (the baselines and "
        "limits every time; models and recommended write the docs' models section)",
    )
    parser.add_argument(
        "--section",
        choices=tuple(SECTIONS),
        help="the docs section to write (default: the one of --configs)",
    )
    args = parser.parse_args(argv)
    section = args.section or args.configs
    if args.from_rows:
        return from_rows([Path(x) for x in args.from_rows.split(",")], section)
    rates = [float(x) for x in args.rates.split(",")]
    generators = args.generators.split(",")
    participants, pilot = args.participants, 40
    if args.quick:
        rates, participants, pilot = rates[:1] + rates[2:3], 6, 10
    configs: list = (
        [*standard_configs(), DynamicsConfig()]
        if args.configs == "all"
        else [
            FilterConfig("li-zhang-2024"),
            DynamicsConfig(),
            DynamicsConfig("trust-dynamics, command weight 1", command_weights=()),
            RecommendedConfig(),
        ]
        if args.configs == "models"
        else [FilterConfig("li-zhang-2024"), DynamicsConfig(), RecommendedConfig()]
    )
    if args.quick:  # a small run: the model's fits stop early
        configs = [
            replace(c, max_iter=8)
            if isinstance(c, DynamicsConfig)
            else replace(c, dynamics=replace(c.dynamics, max_iter=8))
            if isinstance(c, RecommendedConfig)
            else c
            for c in configs
        ]
    cells = [(g, c) for g in generators for c in rates]
    commit = subprocess.run(  # the code that runs: recorded at the start
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    rows: list[Row] = []
    started = time.perf_counter()
    load_start = os.getloadavg()[0]
    specs = [
        (
            i,
            len(cells),
            CellSpec(
                gen,
                rate,
                participants=participants,
                trials=args.trials,
                pilot=pilot,
                seed=args.seed,
            ),
            configs,
        )
        for i, (gen, rate) in enumerate(cells, start=1)
    ]
    if args.jobs > 1:  # cells are independent (each seeds its own generator)
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for part in pool.map(_one_cell, specs):
                rows += part
    else:
        for item in specs:
            rows += _one_cell(item)
    elapsed = time.perf_counter() - started
    table = markdown_table(rows)
    print(table)
    load = os.getloadavg()
    meta = _no_paths(
        f"`{' '.join(['.venv/bin/python', 'bench/validity.py', *(argv or sys.argv[1:])])}` — "
        f"{participants} participants × {args.trials} trials of 150 s per cell (half with a drop), "
        f"a pilot of {pilot} practice trials per cell, seed {args.seed}; commit {commit or '?'}, "
        f"{platform.python_version()}, {elapsed:.0f} s on 2 shared cores "
        f"(load average {load_start:.1f} at the start, {load[0]:.1f} at the end; "
        f"{args.jobs} cell(s) at a time; others were running)."
    )
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "table.md").write_text(meta + "\n\n" + table + "\n", encoding="utf-8")
        (out / "rows.json").write_text(
            json.dumps([r.as_dict() for r in rows], indent=1), encoding="utf-8"
        )
        plot(rows, out / "validity.png")
    else:
        plot(rows, ROOT / "docs" / SECTIONS[section][2])
        write_docs(ROOT / "docs" / "validity.md", docs_tables(rows), meta, section)
    print(f"done in {elapsed:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
