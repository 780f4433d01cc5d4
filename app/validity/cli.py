"""``sartrust validate``: the validity table (app.validity.validation) for your own filter settings.

Runs your configuration of the filter, the paper's default (for comparison) and the three
baselines on synthetic participants of one or more generators at the command rates you give,
and prints a markdown table (or JSON). Progress goes to stderr, one line per cell.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING, Any

from app.trust.options import DRIFT_MODELS, EFFECTS, PRIORS

if TYPE_CHECKING:
    from app.trust.settings import FilterSettings
    from app.validity.validation import DynamicsConfig, FilterConfig, RecommendedConfig


def build_parser(command: str = "validate") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sartrust validate",
        description="Measure the trust filter with your settings against known synthetic trust.",
    )
    p.add_argument(
        "--generators",
        default="brem,participants,renewal,threshold",
        help="comma-separated: brem, participants, renewal, threshold (all)",
    )
    p.add_argument(
        "--commands", default="25", metavar="LIST", help="commands per trial, e.g. 6,12,25 (25)"
    )
    p.add_argument("--participants", type=int, default=24, help="per cell, half with a drop (24)")
    p.add_argument("--trials", type=int, default=4, help="trials per participant (4)")
    p.add_argument("--pilot", type=int, default=40, help="practice trials that ground theta (40)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--protocol",
        metavar="FILE|NAME",
        help="take the filter settings from a protocol's trust block (options below override)",
    )
    p.add_argument("--window", type=float, help="T, s (10)")
    p.add_argument("--memory", type=float, help="W, s (30)")
    p.add_argument("--drift", type=float, help="eps (0.02)")
    p.add_argument("--prior", choices=PRIORS, help="(reported)")
    p.add_argument("--prior-sd", type=float, help="(0.15)")
    p.add_argument(
        "--carry-over",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="carry the posterior between trials (on; --no-carry-over starts each afresh), "
        "as `sartrust infer` says it",
    )
    p.add_argument("--effects", choices=EFFECTS, help="(shared)")
    p.add_argument("--statistics", metavar="LIST", help="extra statistics: recency, refusal")
    p.add_argument("--drift-model", choices=DRIFT_MODELS, help="(uniform)")
    p.add_argument("--drift-sd", type=float, help="slow drift sd of the mixture (0.05)")
    p.add_argument(
        "--probe",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the per-trial probe as an observation (off)",
    )
    p.add_argument("--probe-sd", type=float, help="(0.15)")
    p.add_argument(
        "--theta",
        choices=("pilot", "generator"),
        default="pilot",
        help="pilot: fitted on a pilot's practice, as a study does (default) | generator: the "
        "theta that generated the commands (brem, participants; a diagnostic of grounding)",
    )
    p.add_argument(
        "--model",
        metavar="NAME",
        help="the trust model (app.trust.registry): li-zhang-2024 (default), trust-dynamics, "
        "or recommended (the one each cell's pilot supports on its held-out reports, named in "
        "its row); shown beside the paper's",
    )
    p.add_argument(
        "--parameter-points",
        type=int,
        default=1,
        metavar="K",
        help="trust-dynamics: average the filter over K parameter points drawn from the pilot "
        "fit's Laplace approximation, each weighted by its likelihood of the person's data "
        "(1: the fit's point estimate; default)",
    )
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    return p


def _config(args: argparse.Namespace) -> FilterConfig | DynamicsConfig | RecommendedConfig:
    """The filter settings: a protocol's trust block (if given), then the options given."""
    from app.trust.model import ModelSpec
    from app.trust.registry import DYNAMICS, RECOMMENDED_ALIAS
    from app.trust.settings import FilterSettings
    from app.validity.validation import DynamicsConfig, FilterConfig, RecommendedConfig

    values: dict[str, Any] = {}
    if args.protocol:
        from app.study.protocol import load_protocol

        values = load_protocol(args.protocol).trust.filter_settings().model_dump()
    given: dict[str, Any] = {
        "window": args.window,
        "memory": args.memory,
        "drift": args.drift,
        "prior": args.prior,
        "prior_sd": args.prior_sd,
        "effects": args.effects,
        "drift_model": args.drift_model,
        "drift_sd": args.drift_sd,
        "probe_sd": args.probe_sd,
    }
    if args.statistics is not None:  # "recency,refusal": names checked, in canonical order
        given["statistics"] = ModelSpec.parse("shared", args.statistics).statistics
    if args.carry_over is not None:
        given["carry_over"] = args.carry_over
    if args.probe is not None:
        given["probe_observation"] = args.probe
    given = {k: v for k, v in given.items() if v is not None}
    for key in ("window", "memory", "prior_sd", "drift_sd", "probe_sd"):
        if key in given and not given[key] > 0:
            raise ValueError(f"--{key.replace('_', '-')} must be positive, got {given[key]}")
    if "drift" in given and not 0.0 <= given["drift"] <= 1.0:
        raise ValueError(f"--drift must be in [0, 1], got {given['drift']}")
    recommended = args.model == RECOMMENDED_ALIAS
    k = int(getattr(args, "parameter_points", 1))
    if k < 1:
        raise ValueError(f"--parameter-points must be at least 1, got {k}")
    if args.model is not None and not recommended:
        given["trust_model"] = args.model
    settings = FilterSettings.model_validate({**values, **given})
    if recommended:  # chosen on each cell's pilot (app.trust.selection)
        if args.theta != "pilot":
            raise ValueError("--theta generator: the recommended model is chosen on a pilot")
        return RecommendedConfig(
            settings=settings,
            dynamics=DynamicsConfig(name=DYNAMICS, settings=settings, parameter_points=k),
        )
    if settings.trust_model == DYNAMICS:
        if args.theta != "pilot":
            raise ValueError("--theta generator: only the paper's model has a generator theta")
        return DynamicsConfig(name=DYNAMICS, settings=settings, parameter_points=k)
    if k != 1:
        raise ValueError("--parameter-points: only with --model trust-dynamics or recommended")
    return FilterConfig(name="yours", settings=settings, theta_source=args.theta)


def _describe_model(config: FilterConfig | DynamicsConfig | RecommendedConfig) -> str:
    from app.trust.registry import DYNAMICS, RECOMMENDED_ALIAS
    from app.validity.validation import RecommendedConfig

    if isinstance(config, RecommendedConfig):
        return f"{RECOMMENDED_ALIAS} (the pilot's held-out reports choose; the row names it)"
    if config.settings.trust_model == DYNAMICS:
        return DYNAMICS
    return str(config.settings.model().describe())


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except ValueError as exc:
        print(f"sartrust validate: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    from app.trust.model import DEFAULT_MODEL_NAME
    from app.validity.generators import GENERATORS
    from app.validity.metrics import markdown_table
    from app.validity.validation import CellSpec, FilterConfig, run_cell

    generators = [g.strip() for g in args.generators.split(",") if g.strip()]
    unknown = [g for g in generators if g not in GENERATORS]
    if unknown or not generators:
        raise ValueError(f"--generators: unknown {unknown}; one or more of {', '.join(GENERATORS)}")
    try:
        rates = [float(x) for x in args.commands.split(",")]
    except ValueError:
        raise ValueError(f"--commands: not a list of numbers: {args.commands!r}") from None
    if not rates or any(not 1 <= r <= 500 for r in rates):
        raise ValueError("--commands: each rate must be between 1 and 500 commands per trial")
    for name, least in (("participants", 2), ("trials", 1), ("pilot", 2)):
        if getattr(args, name) < least:
            raise ValueError(f"--{name} must be at least {least}, got {getattr(args, name)}")
    if args.theta == "generator" and not set(generators) <= {"brem", "participants"}:
        raise ValueError("--theta generator: only the brem and participants generators have one")
    config = _config(args)
    default = FilterConfig(DEFAULT_MODEL_NAME)
    configs: list = [config, default] if config != FilterConfig(name="yours") else [config]
    cells = [(g, r) for g in generators for r in rates]
    rows = []
    for i, (gen, rate) in enumerate(cells, start=1):
        spec = CellSpec(
            gen,
            rate,
            participants=args.participants,
            trials=args.trials,
            pilot=args.pilot,
            seed=args.seed,
        )

        def progress(line: str, i: int = i) -> None:
            print(f"[{i}/{len(cells)}] {line}", file=sys.stderr, flush=True)

        rows += run_cell(spec, configs, log=progress)
    if args.json:
        json.dump(
            {
                "config": {
                    "name": config.name,
                    **config.settings.model_dump(mode="json"),
                    "model": _describe_model(config),
                    "theta_source": config.theta_source,
                },
                "rows": [r.as_dict() for r in rows],
            },
            sys.stdout,
            indent=1,
        )
        sys.stdout.write("\n")
    else:
        print(f"{config.name}: {_describe_model(config)}, {_describe(config.settings)}\n")
        print(markdown_table(rows))
    return 0


def _describe(ts: FilterSettings) -> str:
    return (
        f"T={ts.window:g} s, W={ts.memory:g} s, eps={ts.drift:g}, "
        f"drift model {ts.drift_model}"
        + (f" (sd {ts.drift_sd:g})" if ts.drift_model == "mixture" else "")
        + f", prior {ts.prior}, carry-over {'on' if ts.carry_over else 'off'}, "
        + (f"probe observed (sd {ts.probe_sd:g})" if ts.probe_observation else "probe not used")
    )
