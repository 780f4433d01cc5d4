"""``sartrust fit`` and ``sartrust infer`` (heavy imports happen inside ``run``).

Exit codes: 0 success; 2 bad input (usage, unreadable or invalid file: one line on stderr naming
the file, line and problem); 3 the model cannot be fitted as asked (trust not identifiable, a
statistic constant, separation, empty risk set), nothing on stdout; 4 Newton–Raphson did not
converge (fit still prints its JSON, with ``"converged": false``, the last iterate) or the
Hessian is singular (nothing on stdout); 5 a numerical overflow.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Collection, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, TextIO

from app.trust.options import DRIFT_MODELS, EFFECTS, PRIORS

if TYPE_CHECKING:
    from app.trust.design import TrialLog
    from app.trust.filter import WindowResult
    from app.trust.selection import ModelChoice

EXIT_DATA = 2
EXIT_NOT_ESTIMABLE = 3
EXIT_CONVERGENCE = 4
EXIT_NUMERICAL = 5
EXIT_BROKEN_PIPE = 141


def build_parser(command: str) -> argparse.ArgumentParser:
    if command == "fit":
        p = argparse.ArgumentParser(
            prog="sartrust fit",
            description="Fit theta of the relational event model by Newton-Raphson; print JSON.",
        )
        p.add_argument(
            "events", metavar="EVENTS.csv", help="trial,time,sender,receiver,type[,weight]"
        )
        p.add_argument(
            "--trials", metavar="TRIALS.csv", help="trial,start,end (default: first to last event)"
        )
        p.add_argument(
            "--trust",
            metavar="TRUST.csv",
            required=True,
            help="receiver,trust or trial,receiver,trust",
        )
        p.add_argument(
            "--memory", metavar="W", type=float, default=30.0, help="memory window in s (30)"
        )
        p.add_argument("--human", default="H", help="the human's actor id (H)")
        p.add_argument(
            "--ridge", metavar="TAU", type=float, help="Gaussian prior precision tau (MAP)"
        )
        p.add_argument("--theta-pop", metavar="THETA.json", help="prior centre (default 0)")
        p.add_argument("--max-iter", type=int, default=100, help="Newton iterations (100)")
        _model_options(p)
        _model_name_options(p)
        return p
    if command == "infer":
        p = argparse.ArgumentParser(
            prog="sartrust infer",
            description="Run the Bayesian trust filter over an event log; write one CSV row per window end per robot.",
        )
        p.add_argument("events", metavar="EVENTS.csv")
        p.add_argument("--trials", metavar="TRIALS.csv", required=True)
        p.add_argument(
            "--theta", metavar="THETA.json", required=True, help="what `sartrust fit` printed"
        )
        p.add_argument(
            "--window", metavar="T", type=float, default=10.0, help="window length in s (10)"
        )
        p.add_argument(
            "--memory", metavar="W", type=float, default=30.0, help="memory window in s (30)"
        )
        p.add_argument("--drift", metavar="EPS", type=float, default=0.02, help="drift eps (0.02)")
        p.add_argument("--prior", choices=PRIORS, default="uniform")
        p.add_argument("--trust", metavar="TRUST.csv", help="reported trust (for --prior reported)")
        p.add_argument(
            "--risk", metavar="SPEC", default="mean", help="mean | meanvar:B | var:A | cvar:A"
        )
        p.add_argument(
            "--carry-over",
            action=argparse.BooleanOptionalAction,
            default=None,
            help="start each trial from the previous posterior (the paper's model: off unless "
            "given; trust-dynamics: on unless --no-carry-over, which starts each trial fresh "
            "from --trust, relaxed from --reported-at, as a protocol's carry_over: false)",
        )
        p.add_argument("--human", default="H", help="the human's actor id (H)")
        p.add_argument(
            "--robots",
            metavar="R1,R2",
            help="the robots to infer (default: those of --trust and the events, else R1,R2 "
            "when the events name only those)",
        )
        p.add_argument(
            "--drift-model",
            choices=DRIFT_MODELS,
            default="uniform",
            help="uniform (the paper) | mixture: slow Gaussian drift plus sudden change",
        )
        p.add_argument(
            "--drift-sd", metavar="SD", type=float, default=0.05, help="slow drift sd (0.05)"
        )
        p.add_argument(
            "--probes",
            metavar="PROBES.csv",
            help="trial,receiver,trust: the probe answered after each trial, as an observation",
        )
        p.add_argument(
            "--probe-sd", metavar="SD", type=float, default=0.15, help="probe noise sd (0.15)"
        )
        p.add_argument(
            "--reported-at",
            metavar="TIME",
            help="when the --trust report was given, in the trials file's created_at format "
            "(a study export: the last practice game's ended_at): trust-dynamics relaxes trust "
            "from it to the first trial's created_at (default: no time before the first trial)",
        )
        p.add_argument("--out", metavar="FILE.csv", help="output file (default stdout)")
        _model_name_options(p)
        return p
    raise ValueError(f"app.trust.cli serves fit and infer, not {command!r}")


def _model_name_options(p: argparse.ArgumentParser) -> None:
    """--model (app.trust.registry) and the trust-dynamics model's --outcomes, --exposures."""
    p.add_argument(
        "--model",
        metavar="NAME",
        help="li-zhang-2024 (the paper, default) | trust-dynamics | recommended (docs/model.md §10)",
    )
    p.add_argument(
        "--outcomes",
        metavar="OUTCOMES.csv",
        help="trial,time,robot,kind (success|failure): what the view showed (trust-dynamics)",
    )
    p.add_argument(
        "--exposures",
        metavar="EXPOSURES.csv",
        help="trial,time,robot,seconds: the view showed the robot idle (trust-dynamics)",
    )


def _dynamics(args: argparse.Namespace) -> bool:
    from app.trust.registry import DYNAMICS, RECOMMENDED_ALIAS, resolve

    given = getattr(args, "model", None)
    if given == RECOMMENDED_ALIAS and getattr(args, "command", "fit") == "infer":
        name = resolve(given, _model_of_fit(args.theta))  # the model the pilot's fit chose
    else:
        name = resolve(given)
    for option in ("outcomes", "exposures", "reported_at"):
        if name != DYNAMICS and getattr(args, option, None):
            flag = option.replace("_", "-")
            raise ValueError(f"--{flag} needs --model trust-dynamics")
    return name == DYNAMICS


def _model_of_fit(path: str) -> str:
    """The model a fit's JSON is of: its ``model_choice`` (``fit --model recommended``), else
    its ``model`` (trust-dynamics' fits name it), else the paper's."""
    import json

    from app.trust.errors import DataError
    from app.trust.registry import PAPER

    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except OSError as exc:
        raise DataError(f"cannot read: {exc.strerror}", path) from None
    except json.JSONDecodeError as exc:
        raise DataError(f"not valid JSON: {exc.msg}", path, exc.lineno) from None
    if not isinstance(data, dict):
        return PAPER
    choice = data.get("model_choice")
    if isinstance(choice, dict) and isinstance(choice.get("model"), str):
        return str(choice["model"])
    return str(data["model"]) if isinstance(data.get("model"), str) else PAPER


def _choose_model(
    args: argparse.Namespace,
    trials: Sequence[TrialLog],
    trust: Mapping[str, Mapping[str, float]],
    robots: Sequence[str],
    left_out: Collection[str] = (),
) -> ModelChoice:
    """``fit --model recommended``: the model the trials' held-out reports support (each
    trial one person, as a pilot's practice; app.trust.selection)."""
    from app.trust.dynamics_cli import with_outcomes
    from app.trust.dynamics_fit import PersonData
    from app.trust.selection import choose_model
    from app.trust.settings import FilterSettings

    settings = FilterSettings(
        memory=args.memory, effects=args.effects, statistics=tuple(_names(args.statistics))
    )
    trials = with_outcomes(
        trials, getattr(args, "outcomes", None), getattr(args, "exposures", None), left_out
    )
    people = [PersonData(t.trial, [t], [trust[t.trial]]) for t in trials]
    return choose_model(
        people, robots, settings=settings, human=args.human, max_iter=max(args.max_iter, 200)
    )


def _names(text: str) -> list[str]:
    return [x.strip() for x in (text or "").split(",") if x.strip()]


def _model_options(p: argparse.ArgumentParser) -> None:
    """The model extensions of app.trust.model (the default is the paper's li-zhang-2024)."""
    p.add_argument(
        "--effects",
        choices=EFFECTS,
        default="shared",
        help="shared: one trust coefficient (the paper) | type_specific: trust_inquire, trust_instruct",
    )
    p.add_argument(
        "--statistics",
        metavar="LIST",
        default="",
        help="extra statistics, comma-separated: recency, refusal (none)",
    )


def _fail(command: str, message: str, code: int) -> int:
    print(f"sartrust {command}: {message}", file=sys.stderr)
    return code


def run(args: argparse.Namespace) -> int:
    from app.trust import errors

    command = getattr(args, "command", "fit")
    try:
        if command == "fit":
            return _run_fit(args)
        return _run_infer(args)
    except errors.DataError as exc:
        return _fail(command, str(exc), EXIT_DATA)
    except (errors.NotIdentifiableError, errors.SeparationError, errors.EmptyRiskSetError) as exc:
        return _fail(command, str(exc), EXIT_NOT_ESTIMABLE)
    except (errors.ConvergenceError, errors.SingularHessianError) as exc:
        return _fail(command, str(exc), EXIT_CONVERGENCE)
    except errors.NumericalError as exc:
        return _fail(command, str(exc), EXIT_NUMERICAL)
    except ValueError as exc:  # bad option values (memory, window, drift, risk)
        return _fail(command, str(exc), EXIT_DATA)


def _load(
    args: argparse.Namespace, need_spans: bool
) -> tuple[list[TrialLog], tuple[str, ...], float | None]:
    """The trials of the events and trials files; with the trials file's ``created_at`` and
    ``ended_at`` (a study export's) as each trial's real-time ``started_at``/``ended_at``, the
    trust-dynamics model's time between trials (app.trust.io.read_trial_times), and
    ``--reported-at`` on their clock (None: not given)."""
    from app.trust.design import robots_of
    from app.trust.errors import DataError
    from app.trust.io import assemble_trials, read_events, read_trial_times, read_trials, with_times

    events = read_events(args.events, human=args.human)
    spans = read_trials(args.trials) if args.trials else None
    trials = assemble_trials(events, spans, events_file=args.events, trials_file=args.trials or "")
    reported_at = None
    if args.trials:
        times, reported_at = read_trial_times(args.trials, getattr(args, "reported_at", None))
        trials = with_times(trials, times)
    if getattr(args, "reported_at", None) and reported_at is None:
        raise DataError(
            "--reported-at needs the trials file's created_at and ended_at columns",
            args.trials or args.events,
        )
    return trials, robots_of(trials, args.human), reported_at


def _trust(
    args: argparse.Namespace, trials: Sequence[TrialLog], robots: Iterable[str]
) -> tuple[dict[str, dict[str, float]], tuple[str, ...], dict[str, list[str]]]:
    """Reported trust per trial and robot; robots named only in the trust file join the risk set.

    With per-trial trust, the trials without a report for every robot are left out (an export's
    main games without a probe) and named on stderr; the JSON's `trials_left_out` maps each to
    the robots it has no reported trust for."""
    from app.trust.errors import DataError
    from app.trust.io import read_trust, reported_trials, trust_table

    overall, per_trial = read_trust(args.trust)
    named = set(overall) | {r for g in per_trial.values() for r in g}
    named.discard(args.human)
    robots = tuple(sorted(set(robots) | named))
    ids = [t.trial for t in trials]
    left: dict[str, list[str]] = {}
    if per_trial:
        ids, left = reported_trials(per_trial, ids, robots)
        if not ids:
            raise DataError(
                f"no trial has reported trust for every robot ({', '.join(robots)})", args.trust
            )
        if left:
            print(
                f"sartrust fit: left out {len(left)} of {len(left) + len(ids)} trials without "
                f"reported trust for every robot in {args.trust}: {', '.join(left)}",
                file=sys.stderr,
            )
    table = trust_table(overall, per_trial, ids, robots, trust_file=args.trust)
    return table, robots, left


def _run_fit(args: argparse.Namespace) -> int:
    import json
    import warnings

    from app.trust.design import build_design
    from app.trust.errors import ConvergenceWarning, DataError
    from app.trust.fit import fit_brem
    from app.trust.io import read_theta
    from app.trust.model import ModelSpec

    if not args.memory > 0:
        raise ValueError(f"--memory must be positive, got {args.memory}")
    trials, robots, _ = _load(args, need_spans=False)
    if not robots:
        raise DataError("no robots: no actor other than the human", args.events)
    trust, robots, left_out = _trust(args, trials, robots)
    trials = [t for t in trials if t.trial in trust]
    from app.trust.registry import DYNAMICS, RECOMMENDED_ALIAS

    choice = None
    if getattr(args, "model", None) == RECOMMENDED_ALIAS:
        choice = _choose_model(args, trials, trust, robots, left_out)
        print(f"sartrust fit: recommended: {choice.model}: {choice.reason}", file=sys.stderr)
    if (choice.model == DYNAMICS) if choice is not None else _dynamics(args):
        from app.trust.dynamics_cli import run_fit

        return run_fit(args, trials, trust, robots, left_out, choice=choice)
    model = ModelSpec.parse(args.effects, args.statistics)
    design = build_design(
        trials, trust, robots=robots, human=args.human, memory=args.memory, model=model
    )
    theta_pop = read_theta(args.theta_pop) if args.theta_pop else None
    if theta_pop is not None and args.ridge is None:
        raise ValueError("--theta-pop needs --ridge TAU")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        result = fit_brem(
            design,
            theta_pop=theta_pop,
            tau=args.ridge,
            max_iter=args.max_iter,
            on_nonconvergence="warn",
        )
    out = result.to_dict()
    if choice is not None:
        out["model"] = choice.model
        out["model_choice"] = choice.to_dict()
    if left_out:
        out["trials_left_out"] = left_out  # trial: the robots it has no reported trust for
    json.dump(out, sys.stdout, indent=2)
    sys.stdout.write("\n")
    if not result.converged:
        message = next((str(w.message) for w in caught), "Newton-Raphson did not converge")
        return _fail("fit", message + " (the JSON holds the last iterate)", EXIT_CONVERGENCE)
    return 0


def _run_infer(args: argparse.Namespace) -> int:
    from app.trust.design import check_robots, risk_set
    from app.trust.errors import DataError
    from app.trust.io import read_theta, read_trust, trust_table
    from app.trust.model import spec_of_theta
    from app.trust.offline import run_filter
    from app.trust.risk import parse_risk

    risk = parse_risk(args.risk)
    if not args.memory > 0:
        raise ValueError(f"--memory must be positive, got {args.memory}")
    if _dynamics(args):
        return _run_infer_dynamics(args)
    theta = read_theta(args.theta)
    trials, robots, _ = _load(args, need_spans=True)
    if args.prior == "reported" and not args.trust:
        raise ValueError("--prior reported needs --trust TRUST.csv")
    overall, per_trial = read_trust(args.trust) if args.trust else ({}, {})
    if args.robots is not None:
        robots = tuple(r.strip() for r in args.robots.split(","))
        if any(not r for r in robots):
            raise ValueError(f"--robots: an empty robot name in {args.robots!r}")
    else:
        named = set(overall) | {r for g in per_trial.values() for r in g} if args.trust else None
        robots = risk_set(trials, args.human, named)
    try:
        robots = check_robots(trials, robots, args.human)
    except ValueError as exc:
        raise ValueError(f"--robots: {exc}") from None
    g0 = None
    ids = [t.trial for t in trials]
    if args.prior == "reported":
        g0 = trust_table(overall, per_trial, ids, robots, trust_file=args.trust)
    probes = None
    if args.probes:
        p_overall, p_trial = read_trust(args.probes)
        if p_overall:
            raise DataError("probes need a trial column: trial,receiver,trust", args.probes)
        probes = {
            t: {r: g for r, g in p_trial[t].items() if r in robots} for t in ids if t in p_trial
        }
    results = list(  # all windows first: a failure leaves no partial output file
        run_filter(
            trials,
            theta,
            robots=robots,
            window=args.window,
            g0=g0,
            human=args.human,
            memory=args.memory,
            drift=args.drift,
            prior=args.prior,
            risk=risk,
            carry_over=args.carry_over is True,
            model=spec_of_theta(theta),
            drift_model=args.drift_model,
            drift_sd=args.drift_sd,
            probes=probes,
            probe_sd=args.probe_sd,
        )
    )
    if args.out:
        with open(args.out, "w", newline="", encoding="utf-8") as out:
            _write_rows(out, results)
        return 0
    try:
        _write_rows(sys.stdout, results)
        sys.stdout.flush()
    except BrokenPipeError:  # the reader stopped (e.g. `| head`): end quietly, like SIGPIPE
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    return 0


def _run_infer_dynamics(args: argparse.Namespace) -> int:
    from app.trust.design import check_robots, risk_set
    from app.trust.dynamics_cli import run_infer, write_csv
    from app.trust.io import read_trust

    trials, _, reported_at = _load(args, need_spans=True)
    overall, per_trial = read_trust(args.trust) if args.trust else ({}, {})
    g0 = overall or (per_trial.get(trials[0].trial) if trials else None) or None
    robots = (
        tuple(r.strip() for r in args.robots.split(","))
        if args.robots
        else risk_set(trials, args.human, set(g0) if g0 else None)
    )
    robots = check_robots(trials, robots, args.human)
    rows = run_infer(args, trials, robots, g0, reported_at)
    if args.out:
        with open(args.out, "w", newline="", encoding="utf-8") as out:
            write_csv(out, rows)
        return 0
    try:
        write_csv(sys.stdout, rows)
        sys.stdout.flush()
    except BrokenPipeError:
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    return 0


def _write_rows(out: TextIO, results: Iterable[WindowResult]) -> None:
    """The infer CSV: trial,time,robot,trust_level,trust_mean,p0..p10 (repr: exact floats)."""
    import csv

    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(
        ["trial", "time", "robot", "trust_level", "trust_mean", *(f"p{k}" for k in range(11))]
    )
    for r in results:
        writer.writerow(
            [r.trial, repr(r.end), r.robot, repr(r.trust_level), repr(r.trust_mean)]
            + [repr(float(x)) for x in r.posterior]
        )
