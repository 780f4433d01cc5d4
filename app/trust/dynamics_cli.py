"""``sartrust fit`` / ``infer`` with ``--model trust-dynamics`` (app.trust.cli calls these).

Files as for the paper's model (docs/model.md §6), plus ``--outcomes OUTCOMES.csv`` with
``trial,time,robot,kind`` (kind ``success`` | ``failure``: what the view showed the robots do
besides their messages) and ``--exposures EXPOSURES.csv`` with ``trial,time,robot,seconds``
(the seconds of the stretch up to `time` the view showed the robot idle: app.autonomy.seen). ``fit``: each trial is one person (a pilot's practice trial) whose
report after it is the trust file's row for that trial (or the one per robot); it prints the
fit's JSON (app.trust.dynamics_fit.DynamicsFit.to_dict). ``infer``: the trials are one
person's, in trials-file order (the person and the trust carry over; ``--trust`` is read as
the report before the first trial, given at ``--reported-at``; with ``--no-carry-over``, as a
protocol's ``carry_over: false`` runs live, each trial starts fresh from that report, relaxed
over the time from ``--reported-at`` to its start); trust relaxes over the real
time between trials, each trial's ``started_at`` minus the previous one's ``ended_at`` (the
trials file's ``created_at``/``ended_at``: app.trust.io.read_trial_times; 0 without them), as
the live study controller's gap does; it writes the paper's CSV columns, ``pK`` the posterior
moved onto the paper's 11-point grid (the mean is kept).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections.abc import Collection, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from app.trust.design import TrialLog
from app.trust.errors import DataError
from app.trust.outcomes import SEEN_KINDS, Exposure, Outcome

if TYPE_CHECKING:
    from app.trust.dynamics import DynamicsParams, DynamicsResult
    from app.trust.selection import ModelChoice


def read_outcomes(path: str | Path) -> dict[str, list[Outcome]]:
    """Outcomes by trial, each trial's in time order."""
    from app.trust.io import _number, _rows

    name = str(path)
    out: dict[str, list[Outcome]] = {}
    for line, row in _rows(path, ("trial", "time", "robot", "kind")):
        if row["kind"] not in SEEN_KINDS:
            raise DataError(
                f"kind {row['kind']!r} is not one of {', '.join(SEEN_KINDS)}", name, line
            )
        t = _number(row["time"], "time", name, line)
        mine = out.setdefault(row["trial"], [])
        if mine and t < mine[-1].time:
            raise DataError(f"time {t} before the trial's previous outcome", name, line)
        mine.append(Outcome(t, row["robot"], row["kind"]))
    return out


def read_exposures(path: str | Path) -> dict[str, list[Exposure]]:
    """Idle exposures by trial (``trial,time,robot,seconds``), each trial's in time order."""
    from app.trust.io import _number, _rows

    name = str(path)
    out: dict[str, list[Exposure]] = {}
    for line, row in _rows(path, ("trial", "time", "robot", "seconds")):
        t = _number(row["time"], "time", name, line)
        x = _number(row["seconds"], "seconds", name, line)
        if x < 0:
            raise DataError(f"seconds {x} is negative", name, line)
        mine = out.setdefault(row["trial"], [])
        if mine and t < mine[-1].time:
            raise DataError(f"time {t} before the trial's previous exposure", name, line)
        mine.append(Exposure(t, row["robot"], x))
    return out


def with_exposures(
    trials: Sequence[TrialLog], path: str | None, left_out: Collection[str] = ()
) -> list[TrialLog]:
    """`trials` with the idle exposures of `path` (``--exposures``), if given; those of the
    trials `left_out` (an export's games without reported trust) are passed over."""
    if not path:
        return list(trials)
    exposures = read_exposures(path)
    unknown = sorted(set(exposures) - {t.trial for t in trials} - set(left_out))
    if unknown:
        raise DataError(f"exposures of trial(s) not in the events: {', '.join(unknown)}", path)
    out = []
    for t in trials:
        mine = tuple(exposures.get(t.trial, ()))
        if mine and not (t.start <= mine[0].time and mine[-1].time <= t.end):
            raise DataError(f"trial {t.trial}: an exposure outside [{t.start}, {t.end}]", path)
        out.append(replace(t, exposures=mine))
    return out


def with_outcomes(
    trials: Sequence[TrialLog],
    path: str | None,
    exposures: str | None = None,
    left_out: Collection[str] = (),
) -> list[TrialLog]:
    """`trials` with the outcomes of `path` (``--outcomes``) and the idle exposures of
    `exposures` (``--exposures``), each if given; those of the trials `left_out` are passed
    over."""
    trials = with_exposures(trials, exposures, left_out)
    if not path:
        return list(trials)
    outcomes = read_outcomes(path)
    unknown = sorted(set(outcomes) - {t.trial for t in trials} - set(left_out))
    if unknown:
        raise DataError(f"outcomes of trial(s) not in the events: {', '.join(unknown)}", path)
    out = []
    for t in trials:
        mine = tuple(outcomes.get(t.trial, ()))
        if mine and not (t.start <= mine[0].time and mine[-1].time <= t.end):
            raise DataError(f"trial {t.trial}: an outcome outside [{t.start}, {t.end}]", path)
        out.append(replace(t, outcomes=mine))
    return out


def run_fit(
    args: argparse.Namespace,
    trials: Sequence[TrialLog],
    trust: Mapping[str, Mapping[str, float]],
    robots: Sequence[str],
    left_out: Mapping[str, object] | None = None,
    *,
    choice: ModelChoice | None = None,
) -> int:
    """The trust-dynamics fit of the trials with reports; `left_out` (trial: the robots it has
    no report for) goes into the JSON as the paper's fit has it; `choice` (``--model
    recommended``: the model choice that named this model) goes into it as ``model_choice``,
    and its command weight is used."""
    from app.trust.dynamics_fit import PersonData, choose_command_weight, fit_dynamics

    trials = with_outcomes(
        trials, getattr(args, "outcomes", None), getattr(args, "exposures", None), left_out or ()
    )
    people = [PersonData(t.trial, [t], [trust[t.trial]]) for t in trials]
    max_iter = max(args.max_iter, 200)
    # how much the commands may move trust: cross-validated on the reports, then the fit at it
    # (the choice's own fit of everyone, with standard errors; the model choice's is refitted)
    if choice is None:
        weights = choose_command_weight(
            people,
            robots,
            memory=args.memory,
            human=args.human,
            max_iter=max_iter,
            standard_errors=True,
        )
        result = weights.fit
    else:
        weights = choice.weight_choice
        result = fit_dynamics(
            people,
            robots,
            memory=args.memory,
            human=args.human,
            max_iter=max_iter,
            command_weight=weights.weight,
        )
    out = result.to_dict()
    out["command_weight_choice"] = weights.to_dict()
    if choice is not None:
        out["model_choice"] = choice.to_dict()
    if left_out:
        out["trials_left_out"] = dict(left_out)
    json.dump(out, sys.stdout, indent=2)
    sys.stdout.write("\n")
    print(result.summary(), file=sys.stderr)
    return 0


def read_params(path: str) -> DynamicsParams:
    """The model's parameters from a fit's JSON (its "params") or a bare parameters object."""
    from app.trust.dynamics import DynamicsParams

    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
        if isinstance(data, dict) and "params" in data:
            data = data["params"]
        return DynamicsParams.from_dict(data)
    except OSError as exc:
        raise DataError(f"cannot read: {exc.strerror}", path) from None
    except (ValueError, TypeError) as exc:
        raise DataError(f"not trust-dynamics parameters: {exc}", path) from None


def run_infer(
    args: argparse.Namespace,
    trials: Sequence[TrialLog],
    robots: Sequence[str],
    g0: Mapping[str, float] | None,
    reported_at: float | None = None,
) -> list[list[str]]:
    """The infer CSV's rows (all computed before anything is written); `reported_at`: when
    the report `g0` was given, on the clock of the trials' ``started_at``/``ended_at``."""
    from app.trust.dynamics import DynamicsFilter
    from app.trust.dynamics_fit import run_trial, trial_gaps

    trials = with_outcomes(
        trials, getattr(args, "outcomes", None), getattr(args, "exposures", None)
    )
    params = read_params(args.theta)
    # carry-over (the default): the trials are one filter run; without it (--no-carry-over, a
    # protocol's carry_over: false) each trial starts fresh from the report g0, as live
    carry = getattr(args, "carry_over", None) is not False
    filt = DynamicsFilter(params, robots, human=args.human, memory=args.memory, carry_over=carry)
    rows: list[list[str]] = []

    def write(t_k: float, results: list[DynamicsResult]) -> None:
        for r in results:
            rows.append(
                [r.trial, repr(t_k), r.robot, repr(r.trust_level), repr(r.trust_mean)]
                + [repr(float(x)) for x in r.posterior11]
            )

    # the real time between trials (their started_at/ended_at: a study export's trials.csv
    # created_at/ended_at), and before the first from when the report g0 was given; without
    # carry-over every trial's from the report (app.study.trials.carry_over's report_gap)
    since = reported_at if g0 else None
    try:
        gaps = trial_gaps(trials, since) if carry else [trial_gaps([t], since)[0] for t in trials]
    except ValueError as exc:
        raise DataError(str(exc), args.trials) from None
    for k, trial in enumerate(trials):
        fresh = k == 0 or not carry
        filt.start_trial(trial.trial, trial.start, g0 if fresh else None, gaps[k])
        run_trial(filt, trial, args.window, write)
    return rows


def write_csv(out: TextIO, rows: list[list[str]]) -> None:
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(
        ["trial", "time", "robot", "trust_level", "trust_mean", *(f"p{k}" for k in range(11))]
    )
    writer.writerows(rows)


__all__ = [
    "read_exposures",
    "read_outcomes",
    "read_params",
    "run_fit",
    "run_infer",
    "with_exposures",
    "with_outcomes",
    "write_csv",
]
