"""Where trust-preserved SA's simulated effect comes from: trust source × start-up reveal × model.

    python -m app.simulation.sources [--participants 16] [--studies K] [--seed S] [--jobs J]
                                     [--protocol FILE] [--combos off:filter,...] [--out DIR]
                                     [--dynamics FIT.json]

simulates K studies of N synthetic participants (`sartrust simulate`'s path, the simulation
protocol by default) for every combination of

- the trust source trust-preserved SA acts on (`--trust-source`: `filter`, the live filter;
  `latent`, the participant's own latent trust, the strategy's ceiling; `constant`, the trust
  reported after practice, no inference), and
- whether the start-up repairs may reveal the hidden gas (`autonomy.reveal.startup`: true, the
  default protocol's reading of SPEC §4; false: only after a detected drop), and
- for the trust source `filter`, the trust model the live filter runs (`trust.model`: the
  paper's `li-zhang-2024`, or `trust-dynamics` with the protocol's `trust.dynamics` population,
  or the `params` of `--dynamics FIT.json`). With `latent` or `constant` the strategy does not
  read the filter, so the model does not change the study (it runs the paper's),

study k of every combination with the same seed (the same participants and scenarios), the
combinations interleaved so that an interrupted run is balanced (`--combos` names some, as
`off:filter` = start-up reveal off, trust source filter, the paper's model, or
`off:filter:trust-dynamics`; default all eight, the reveal off first).
A run into a DIR that holds a sources.json of the same protocol and size keeps its studies and
runs only the missing ones, so an interrupted run is resumed by the same command. Each study is tested with
`sartrust analyze`'s own analysis. It writes DIR/sources.json (every study's results: success and
commands per condition, the paired t's d_z and p, the two-sample t's p; and, per study, the
filter's accuracy against the latent trust beside the constants) and DIR/sources.md (the tables
of docs/participants.md, "Where the effect comes from") after every study, and prints the
Markdown at the end.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

SOURCES = ("filter", "latent", "constant")
REVEAL = (True, False)
PAPER_MODEL = "li-zhang-2024"
MODELS = (PAPER_MODEL, "trust-dynamics")
#: (start-up reveal, trust source, model) in the order they are run: the filter under each
#: model, then the latent and constant sources (which do not read the filter)
COMBOS = tuple(
    (startup, source, model)
    for startup in (False, True)
    for source, model in (
        ("filter", PAPER_MODEL),
        ("filter", "trust-dynamics"),
        ("latent", PAPER_MODEL),
        ("constant", PAPER_MODEL),
    )
)
MEASURES = ("success_rate", "commands")
ALPHA = 0.05


def with_reveal(protocol: Any, startup: bool) -> Any:
    """`protocol` with `autonomy.reveal.startup` set (in every condition's own section too)."""
    from app.study.protocol import Protocol

    data = protocol.model_dump(mode="json")
    data["autonomy"].setdefault("reveal", {})["startup"] = startup
    for c in data["main"]["conditions"]:
        if c.get("autonomy"):
            c["autonomy"].setdefault("reveal", {})["startup"] = startup
    return Protocol.model_validate(data)


def with_model(protocol: Any, model: str, dynamics: dict[str, Any] | None = None) -> Any:
    """`protocol` with `trust.model` set (and `trust.dynamics` when given)."""
    from app.study.protocol import Protocol

    data = protocol.model_dump(mode="json")
    data["trust"]["model"] = model
    data["trust"].pop("trust_model", None)
    if dynamics is not None:
        data["trust"]["dynamics"] = dynamics
    return Protocol.model_validate(data)


def _model(study: dict[str, Any]) -> str:
    return str(study.get("model", PAPER_MODEL))


def accuracy(url: str) -> dict[str, Any]:
    """RMSE of the filter's trust level and of constants against the latent trust (main phase).

    Over every main-phase window of both conditions: the filter's level (the posterior mean),
    the constant 0.5, the study's mean latent trust (a constant that knows the population) and
    the trust each participant reported after practice; with the filter's correlation."""
    import numpy as np
    from sqlalchemy.orm import Session

    from app.data.db import make_engine
    from app.data.repositories import simulation as simulation_repo

    engine = make_engine(url)
    try:
        with Session(engine) as s:
            rows = simulation_repo.windows_beside_latent(s)
    finally:
        engine.dispose()
    if any(r.level is None for r in rows):
        raise ValueError("a main-phase trust window without a level: no filter accuracy")
    level = np.array([float(r.level) for r in rows if r.level is not None])
    latent = np.array([r.trust_mean for r in rows])
    reported = np.array(
        [float((r.reported_trust or {})[r.robot]) for r in rows]  # reported_trust: {robot: g}
    )

    def rmse(x: Any) -> float:
        return float(np.sqrt(np.mean((np.asarray(x) - latent) ** 2)))

    return {
        "windows": len(rows),
        "filter": rmse(level),
        "constant_0.5": rmse(np.full_like(latent, 0.5)),
        "population_mean": rmse(np.full_like(latent, latent.mean())),
        "reported": rmse(reported),
        "filter_corr": float(np.corrcoef(level, latent)[0, 1]),
    }


def reveals(url: str) -> dict[str, dict[str, Any]]:
    """Per strategy, the main games in which a repair revealed the hidden gas and how they went.

    A repair reveals the gas when show critical states starts showing it on the map or a seek
    confirmation names it (`gas_revealed` game events with that strategy; a status report that
    names the gas task is not a repair and not counted). Per strategy: games and successes, the
    games with a repair reveal and their successes, the same for the condition's first game,
    and the mean seconds per game the map showed the gas."""
    from sqlalchemy.orm import Session

    from app.data.db import make_engine
    from app.data.repositories import simulation as simulation_repo

    engine = make_engine(url)
    try:
        with Session(engine) as s:
            games = simulation_repo.main_games(s)
            events = simulation_repo.main_game_events(s, "gas_revealed")
    finally:
        engine.dispose()
    by_trial: dict[int, list[tuple[float, dict[str, Any]]]] = {}
    for e in events:
        by_trial.setdefault(e.trial_id, []).append((e.time, e.data))
    out: dict[str, dict[str, Any]] = {}
    for game in games:
        row = out.setdefault(
            str(game.strategy),
            {
                k: 0
                for k in (
                    "games",
                    "won",
                    "revealed",
                    "revealed_won",
                    "first",
                    "first_won",
                    "first_revealed",
                    "first_revealed_won",
                )
            }
            | {"map_seconds": 0.0},
        )
        revealed, shown_since, shown = False, None, 0.0
        for t, d in by_trial.get(game.trial_id, []):
            if d.get("strategy") == "seek_confirmation":
                revealed = True
            elif d.get("strategy") == "show_critical_states":
                if d.get("shown"):
                    revealed, shown_since = True, t
                elif shown_since is not None:
                    shown, shown_since = shown + t - shown_since, None
        if shown_since is not None:
            shown += game.time - shown_since
        won = game.success
        row["games"] += 1
        row["won"] += won
        row["revealed"] += revealed
        row["revealed_won"] += revealed and won
        row["map_seconds"] += shown
        if game.index_in_condition == 1:
            row["first"] += 1
            row["first_won"] += won
            row["first_revealed"] += revealed
            row["first_revealed_won"] += revealed and won
    return out


def one(args: tuple[Any, int, int, str, bool, str]) -> dict[str, Any]:
    """One study of combination (source, startup reveal, model); its tests and the filter's
    accuracy."""
    protocol, n, seed, source, startup, model = args
    from app.analysis.data import from_database
    from app.analysis.study import analyse
    from app.simulation.study import simulate_study

    started = time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'study.sqlite'}"
        simulate_study(protocol, url, n, seed=seed, trust_source=source)
        results = analyse(from_database(url, study=protocol.name))
        acc = accuracy(url)
        shown = reveals(url)
    out: dict[str, Any] = {
        "source": source,
        "startup_reveal": startup,
        "model": model,
        "seed": seed,
        "n": n,
    }
    for t in results.tests:
        if t.measure not in MEASURES or t.test not in ("paired t", "two-sample t"):
            continue
        key = f"{t.measure}/{t.test}"
        out[key] = {
            "a": t.condition_a,
            "b": t.condition_b,
            "mean_a": t.mean_a,
            "mean_b": t.mean_b,
            "p": t.p,
            # second condition minus first: analyze's d_z is first - second
            "d_z": -t.effect if t.effect is not None else None,
        }
    out["accuracy"] = acc
    out["reveals"] = shown
    out["cpu_seconds"] = round(time.process_time() - started, 1)
    return out


def _ci(xs: list[float]) -> tuple[float, float]:
    from scipy import stats

    if len(xs) < 2:
        return (math.nan, math.nan)
    m, se = statistics.fmean(xs), statistics.stdev(xs) / math.sqrt(len(xs))
    h = float(stats.t.ppf(0.975, len(xs) - 1)) * se
    return (m - h, m + h)


def summarise(studies: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per combination and measure: effect (TP − baseline) mean, 95% CI, median, range; d_z; power."""
    rows = []
    for startup, source, model in _cells():
        done = [
            s
            for s in studies
            if s["source"] == source and s["startup_reveal"] == startup and _model(s) == model
        ]
        if not done:
            continue
        for measure in MEASURES:
            paired = [s[f"{measure}/paired t"] for s in done if f"{measure}/paired t" in s]
            two = [s[f"{measure}/two-sample t"] for s in done if f"{measure}/two-sample t" in s]
            diffs = [
                t["mean_b"] - t["mean_a"]
                for t in paired
                if t["mean_a"] is not None and t["mean_b"] is not None
            ]
            dz = [t["d_z"] for t in paired if t["d_z"] is not None]
            rows.append(
                {
                    "startup_reveal": startup,
                    "source": source,
                    "model": model,
                    "measure": measure,
                    "studies": len(done),
                    "effect_mean": statistics.fmean(diffs) if diffs else None,
                    "effect_ci": _ci(diffs),
                    "effect_median": statistics.median(diffs) if diffs else None,
                    "effect_range": (min(diffs), max(diffs)) if diffs else None,
                    "d_z_mean": statistics.fmean(dz) if dz else None,
                    "power_paired": sum(1 for t in paired if (t["p"] or 1) < ALPHA) / len(done),
                    "power_two_sample": sum(1 for t in two if (t["p"] or 1) < ALPHA) / len(done),
                }
            )
    return rows


def _cells() -> list[tuple[bool, str, str]]:
    """Every (start-up reveal, source, model) in table order: the reveal on first."""
    return [
        (startup, source, model) for startup in REVEAL for source in SOURCES for model in MODELS
    ]


def _label(source: str, model: str) -> str:
    return f"{source} ({model})" if source == "filter" or model != PAPER_MODEL else source


def reveal_table(studies: list[dict[str, Any]]) -> list[str]:
    """Trust-preserved games in which a repair revealed the gas, pooled over the studies."""
    lines = [
        "**Trust-preserved games in which a repair revealed the gas** (show critical states or "
        "seek confirmation; pooled over the studies; baseline success beside them)",
        "",
        "| start-up repairs reveal the gas | trust source | TP games | revealed | success when "
        "revealed | success otherwise | first TP game: revealed, success | map shows the gas, "
        "s/game | baseline success |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for startup, source, model in _cells():
        done = [
            s["reveals"]
            for s in studies
            if s["source"] == source
            and s["startup_reveal"] == startup
            and _model(s) == model
            and "reveals" in s
        ]
        if not done:
            continue
        tp = {
            k: sum(d.get("trust_preserved", {}).get(k, 0) for d in done)
            for k in done[0].get("trust_preserved", {})
        }
        base = {k: sum(d.get("baseline", {}).get(k, 0) for d in done) for k in ("games", "won")}
        if not tp.get("games"):
            continue
        other = tp["games"] - tp["revealed"]
        lines.append(
            f"| {'yes (default)' if startup else 'no'} | {_label(source, model)} | "
            f"{tp['games']} | "
            f"{tp['revealed']} | {_pct(tp['revealed_won'], tp['revealed'])} | "
            f"{_pct(tp['won'] - tp['revealed_won'], other)} | "
            f"{tp['first_revealed']} of {tp['first']}, {_pct(tp['first_won'], tp['first'])} | "
            f"{tp['map_seconds'] / tp['games']:.1f} | {_pct(base['won'], base['games'])} |"
        )
    return [*lines, ""]


def _pct(k: float, n: float) -> str:
    return f"{100 * k / n:.1f}% ({int(k)}/{int(n)})" if n else "–"


def _f(x: float | None, digits: int = 1) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x:+.{digits}f}"


def markdown(studies: list[dict[str, Any]]) -> str:
    rows = summarise(studies)
    scale = {"success_rate": 100.0, "commands": 1.0}
    unit = {"success_rate": "points", "commands": "commands/game"}
    lines = []
    for measure in MEASURES:
        lines += [
            f"**{measure}** (Trust-preserved − Baseline, {unit[measure]}; mean [95% CI], "
            "median [min, max] over the studies; mean d_z; power = share of studies with "
            f"p < {ALPHA})",
            "",
            "| start-up repairs reveal the gas | trust source | studies | effect, mean [95% CI] "
            "| median [min, max] | d_z | power (paired t) | power (two-sample t) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            if r["measure"] != measure or r["effect_mean"] is None:
                continue
            k = scale[measure]
            lo, hi = r["effect_ci"]
            mn, mx = r["effect_range"]
            lines.append(
                f"| {'yes (default)' if r['startup_reveal'] else 'no'} | "
                f"{_label(r['source'], r['model'])} | "
                f"{r['studies']} | {_f(k * r['effect_mean'])} [{_f(k * lo)}, {_f(k * hi)}] | "
                f"{_f(k * r['effect_median'])} [{_f(k * mn)}, {_f(k * mx)}] | "
                f"{_f(r['d_z_mean'], 2)} | {r['power_paired']:.2f} | {r['power_two_sample']:.2f} |"
            )
        lines.append("")
    lines += reveal_table(studies)
    for model in MODELS:
        acc = [s["accuracy"] for s in studies if s["source"] == "filter" and _model(s) == model]
        if not acc:
            continue
        lines += [
            f"**The filter's accuracy, {model}** (main-phase windows of both conditions, trust "
            "source `filter`; RMSE against the latent trust, median [min, max] over the studies)",
            "",
            "| estimate | RMSE |",
            "|---|---|",
        ]
        for key, label in (
            ("filter", "the filter's trust level (posterior mean)"),
            ("constant_0.5", "the constant 0.5"),
            ("population_mean", "a constant at the study's mean latent trust"),
            ("reported", "the trust reported after practice"),
        ):
            xs = [a[key] for a in acc]
            lines.append(
                f"| {label} | {statistics.median(xs):.3f} [{min(xs):.3f}, {max(xs):.3f}] |"
            )
        cs = [a["filter_corr"] for a in acc]
        lines.append(
            f"\nThe filter's correlation with the latent trust: {statistics.median(cs):.2f} "
            f"[{min(cs):.2f}, {max(cs):.2f}]; {sum(a['windows'] for a in acc)} windows.\n"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from app.simulation.cli import SIM_PROTOCOL
    from app.study.protocol import ProtocolError, load_protocol

    parser = argparse.ArgumentParser(prog="python -m app.simulation.sources")
    parser.add_argument("--participants", type=int, default=16)
    parser.add_argument("--studies", type=int, default=10, help="studies per combination")
    parser.add_argument("--seed", type=int, default=1, help="seed of the first study")
    parser.add_argument("--jobs", type=int, default=1, help="studies at once (processes)")
    parser.add_argument("--protocol", default=str(SIM_PROTOCOL))
    parser.add_argument(
        "--combos",
        default=",".join(
            f"{'on' if r else 'off'}:{s}" + ("" if m == PAPER_MODEL else f":{m}")
            for r, s, m in COMBOS
        ),
        help="start-up reveal, trust source and (for the filter) model, e.g. "
        "off:filter,off:filter:trust-dynamics,on:constant (default: all eight)",
    )
    parser.add_argument(
        "--dynamics",
        default=None,
        metavar="FIT.json",
        help="the trust-dynamics population (a fit's JSON or its params; default: the "
        "protocol's trust.dynamics)",
    )
    parser.add_argument("--out", default="sources")
    args = parser.parse_args(argv)
    combos: list[tuple[bool, str, str]] = []
    for item in (c.strip() for c in args.combos.split(",") if c.strip()):
        reveal, _, rest = item.partition(":")
        source, _, model = rest.partition(":")
        model = model or PAPER_MODEL
        if reveal not in ("on", "off") or source not in SOURCES or model not in MODELS:
            combos = []
            break
        combos.append((reveal == "on", source, model))
    if args.participants < 2 or args.studies < 1 or args.jobs < 1 or not combos:
        print(
            "sources: --participants >= 2, --studies >= 1, --jobs >= 1, "
            f"--combos of on|off:{'|'.join(SOURCES)}[:{'|'.join(MODELS)}]",
            file=sys.stderr,
        )
        return 2
    try:
        base = load_protocol(args.protocol)
    except ProtocolError as exc:
        print(f"sources: {exc}", file=sys.stderr)
        return 2
    dynamics = None
    if args.dynamics:
        try:
            dynamics = json.loads(Path(args.dynamics).read_text())
        except (OSError, ValueError) as exc:
            print(f"sources: --dynamics: {exc}", file=sys.stderr)
            return 2
    try:
        variants = {
            (startup, model): with_model(with_reveal(base, startup), model, dynamics)
            for startup in REVEAL
            for model in MODELS
        }
    except ValueError as exc:  # pydantic's ValidationError is one
        print(f"sources: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    studies: list[dict[str, Any]] = []
    previous = out / "sources.json"
    if previous.exists():  # resume: keep the studies of the same protocol and size
        old = json.loads(previous.read_text())
        if old.get("protocol") == base.name and old.get("participants") == args.participants:
            studies = list(old.get("studies", []))
    done_keys = {(s["startup_reveal"], s["source"], _model(s), s["seed"]) for s in studies}
    jobs = [
        (variants[(startup, model)], args.participants, args.seed + k, source, startup, model)
        for k in range(args.studies)
        for startup, source, model in combos
        if (startup, source, model, args.seed + k) not in done_keys
    ]
    total = len(jobs) + len(studies)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()

    def record(res: dict[str, Any]) -> None:
        studies.append(res)
        meta = {
            "protocol": base.name,
            "participants": args.participants,
            "studies_per_combination": args.studies,
            "seed": args.seed,
            "done": len(studies),
            "of": total,
            "complete": len(studies) == total,
            "wall_seconds": round(time.monotonic() - started, 1),
            "summary": summarise(studies),
            "studies": studies,
        }
        (out / "sources.json").write_text(json.dumps(meta, indent=2))
        (out / "sources.md").write_text(markdown(studies) + "\n")
        print(
            f"{len(studies)}/{total}: {res['source']} ({res['model']}), "
            f"startup reveal {res['startup_reveal']}, "
            f"seed {res['seed']} ({time.monotonic() - started:.0f} s)",
            file=sys.stderr,
        )

    if args.jobs == 1:
        for job in jobs:
            record(one(job))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=args.jobs, mp_context=ctx) as pool:
            futures = [pool.submit(one, job) for job in jobs]
            for fut in as_completed(futures):
                record(fut.result())
    print(markdown(studies))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
