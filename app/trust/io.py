"""Readers (with validation) and writers for the foreign-data files of SPEC §6.

- ``events.csv``: ``trial,time,sender,receiver,type[,weight]``, times in seconds from the trial
  start, in log order within a trial (non-decreasing; trials may interleave);
- ``trials.csv``: ``trial,start,end``, optionally ``created_at,ended_at`` (when the trial
  began and ended in real time: a study export's columns; read by ``read_trial_times``);
- ``trust.csv``: ``receiver,trust`` or ``trial,receiver,trust``, trust in [0, 1];
- a theta JSON file: what ``sartrust fit`` prints, or a bare ``{statistic: value}`` object.

Every problem raises DataError naming the file, the line (the header is line 1) and the problem.
Extra columns are ignored; column names are matched after trimming spaces, case-insensitively.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path

from app.trust.design import TrialLog
from app.trust.errors import DataError
from app.trust.events import EVENT_TYPES, HUMAN, MODELLED_TYPES, RelationalEvent


def _rows(
    path: str | Path, required: Sequence[str], optional: Sequence[str] = ()
) -> Iterator[tuple[int, dict[str, str]]]:
    name = str(path)
    try:
        fh = open(path, newline="", encoding="utf-8-sig")  # noqa: SIM115 (closed below)
    except OSError as exc:
        raise DataError(f"cannot read: {exc.strerror}", name) from None
    with fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            raise DataError("empty file (no header)", name, 1)
        cols = [h.strip().lower() for h in header]
        missing = [c for c in required if c not in cols]
        if missing:
            raise DataError(
                f"missing column(s) {', '.join(missing)} (header is {','.join(header)})", name, 1
            )
        index = {c: cols.index(c) for c in (*required, *optional) if c in cols}
        for line, row in enumerate(reader, start=2):
            if not row or all(not cell.strip() for cell in row):
                continue
            if len(row) < len(cols):
                raise DataError(f"{len(row)} fields, the header has {len(cols)}", name, line)
            yield line, {c: row[i].strip() for c, i in index.items()}


def _number(value: str, what: str, name: str, line: int) -> float:
    try:
        x = float(value)
    except ValueError:
        raise DataError(f"{what} {value!r} is not a number", name, line) from None
    if not math.isfinite(x):
        raise DataError(f"{what} {value!r} is not finite", name, line)
    return x


def read_events(
    path: str | Path, *, human: str = HUMAN
) -> dict[str, list[tuple[int, RelationalEvent]]]:
    """Events by trial (in order of first appearance), each as (line, event), in log order."""
    name = str(path)
    by_trial: dict[str, list[tuple[int, RelationalEvent]]] = {}
    for line, row in _rows(path, ("trial", "time", "sender", "receiver", "type"), ("weight",)):
        trial = row["trial"]
        if not trial:
            raise DataError("empty trial id", name, line)
        time = _number(row["time"], "time", name, line)
        sender, receiver, kind = row["sender"], row["receiver"], row["type"].lower()
        if kind not in EVENT_TYPES:
            raise DataError(
                f"unknown type {row['type']!r} (known: {', '.join(EVENT_TYPES)})", name, line
            )
        if not sender or not receiver:
            raise DataError("empty sender or receiver", name, line)
        if sender == receiver:
            raise DataError(f"sender and receiver are both {sender!r}", name, line)
        if kind in MODELLED_TYPES and sender != human:
            raise DataError(
                f"{kind} must be sent by the human {human!r}, not {sender!r} (see --human)",
                name,
                line,
            )
        if kind not in MODELLED_TYPES and receiver != human:
            raise DataError(
                f"{kind} must be sent to the human {human!r}, not {receiver!r} (see --human)",
                name,
                line,
            )
        weight = 1.0
        if row.get("weight"):
            weight = _number(row["weight"], "weight", name, line)
            if weight < 0:
                raise DataError(f"weight {weight:g} is negative", name, line)
        events = by_trial.setdefault(trial, [])
        if events and time < events[-1][1].time:
            raise DataError(
                f"time {time:g} is before the previous event of trial {trial} "
                f"({events[-1][1].time:g}, line {events[-1][0]}): times must not decrease within a trial",
                name,
                line,
            )
        events.append((line, RelationalEvent(time, sender, receiver, kind, weight)))
    return by_trial


def read_trials(path: str | Path) -> dict[str, tuple[float, float]]:
    """Trial spans ``{trial: (start, end)}`` in file order."""
    name = str(path)
    out: dict[str, tuple[float, float]] = {}
    for line, row in _rows(path, ("trial", "start", "end")):
        trial = row["trial"]
        if not trial:
            raise DataError("empty trial id", name, line)
        if trial in out:
            raise DataError(f"trial {trial} appears twice", name, line)
        start = _number(row["start"], "start", name, line)
        end = _number(row["end"], "end", name, line)
        if end < start:
            raise DataError(f"end {end:g} is before start {start:g}", name, line)
        out[trial] = (start, end)
    return out


#: the trials file's real-time columns: when the trial was created (a study export's
#: ``created_at``, the moment the live controller measures the time between trials to) and
#: when it ended
TIME_COLUMNS = ("created_at", "ended_at")


def parse_moment(value: str) -> float | datetime:
    """A moment as the trials file gives it: seconds on the person's clock (a number), or an
    ISO 8601 date and time (a study export's; without a zone it is read as UTC).
    ValueError if it is neither."""
    try:
        x = float(value)
    except ValueError:
        pass
    else:
        if not math.isfinite(x):
            raise ValueError(f"{value!r} is not finite")
        return x
    try:
        t = datetime.fromisoformat(value)
    except ValueError:
        raise ValueError(
            f"{value!r} is neither seconds nor an ISO 8601 time (2026-05-01T10:00:00+00:00)"
        ) from None
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t


def on_one_clock(
    moments: Sequence[float | datetime | None], what: str = "times"
) -> list[float | None]:
    """`moments` as seconds on one clock: numbers as they are; ISO times as the seconds since
    the earliest of them (differences exact to the microsecond, as the live controller takes
    them). ValueError if numbers and ISO times are mixed."""
    times = [m for m in moments if isinstance(m, datetime)]
    if times and len(times) < sum(m is not None for m in moments):
        raise ValueError(f"{what} mix seconds and ISO 8601 times")
    origin = min(times) if times else None
    out: list[float | None] = []
    for m in moments:
        if isinstance(m, datetime):
            assert origin is not None
            out.append((m - origin).total_seconds())
        else:
            out.append(None if m is None else float(m))
    return out


def read_trial_times(
    path: str | Path, reported_at: str | None = None
) -> tuple[dict[str, tuple[float | None, float | None]], float | None]:
    """When each trial of a trials file began and ended in real time, ``{trial: (created_at,
    ended_at)}`` as seconds on one clock (``on_one_clock``; an empty cell: not known), and
    `reported_at` (when the report read before the first trial was given, in the file's
    format) on the same clock. ``{}`` when the file has neither column (a file of
    ``trial,start,end`` only: nothing known between trials)."""
    name = str(path)
    lines: list[int] = []
    trials: list[str] = []
    moments: list[float | datetime | None] = []
    present = False
    for line, row in _rows(path, ("trial",), TIME_COLUMNS):
        present = present or any(c in row for c in TIME_COLUMNS)
        for c in TIME_COLUMNS:
            value = row.get(c, "")
            try:
                moments.append(parse_moment(value) if value else None)
            except ValueError as exc:
                raise DataError(f"{c} {exc}", name, line) from None
        lines.append(line)
        trials.append(row["trial"])
    if not present:
        return {}, None
    extra: float | datetime | None = None
    if reported_at:
        try:
            extra = parse_moment(reported_at)
        except ValueError as exc:
            raise DataError(f"--reported-at {exc}", name) from None
    try:
        seconds = on_one_clock([*moments, extra], f"{', '.join(TIME_COLUMNS)} and --reported-at")
    except ValueError as exc:
        raise DataError(str(exc), name) from None
    out: dict[str, tuple[float | None, float | None]] = {}
    for k, (line, trial) in enumerate(zip(lines, trials, strict=True)):
        began, ended = seconds[2 * k], seconds[2 * k + 1]
        if began is not None and ended is not None and ended < began:
            raise DataError(
                f"ended_at is {began - ended:g} s before created_at (trial {trial})", name, line
            )
        out[trial] = (began, ended)
    return out, seconds[-1]


def with_times(
    trials: Sequence[TrialLog], times: Mapping[str, tuple[float | None, float | None]]
) -> list[TrialLog]:
    """`trials` with the real-time ``started_at``/``ended_at`` of ``read_trial_times``."""
    from dataclasses import replace

    out = []
    for t in trials:
        began, ended = times.get(t.trial, (None, None))
        out.append(replace(t, started_at=began, ended_at=ended))
    return out


def read_trust(path: str | Path) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
    """Reported trust: (one value per robot, per-trial values) — one of the two is empty."""
    name = str(path)
    overall: dict[str, float] = {}
    per_trial: dict[str, dict[str, float]] = {}
    with_trial = None
    for line, row in _rows(path, ("receiver", "trust"), ("trial",)):
        if with_trial is None:
            with_trial = "trial" in row
        receiver = row["receiver"]
        if not receiver:
            raise DataError("empty receiver", name, line)
        g = _number(row["trust"], "trust", name, line)
        if not 0.0 <= g <= 1.0:
            raise DataError(
                f"trust {g:g} is outside [0, 1] (divide a 0-10 answer by 10)", name, line
            )
        if with_trial:
            trial = row["trial"]
            if not trial:
                raise DataError("empty trial id", name, line)
            table = per_trial.setdefault(trial, {})
        else:
            table = overall
        if receiver in table:
            raise DataError(f"trust for {receiver} given twice", name, line)
        table[receiver] = g
    if with_trial is None:
        raise DataError("no rows", name, 2)
    return overall, per_trial


def read_theta(path: str | Path) -> dict[str, float]:
    """theta from a JSON file: ``{"theta": {...}, ...}`` (fit's output) or ``{name: value}``."""
    name = str(path)
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except OSError as exc:
        raise DataError(f"cannot read: {exc.strerror}", name) from None
    except json.JSONDecodeError as exc:
        raise DataError(f"not valid JSON: {exc.msg}", name, exc.lineno) from None
    if isinstance(data, dict) and isinstance(data.get("theta"), dict):
        data = data["theta"]
    if not isinstance(data, dict):
        raise DataError("expected a JSON object of statistic: value", name)
    from app.trust.model import spec_of_theta

    names = spec_of_theta(data).names  # the paper's six, or an extension's (app.trust.model)
    missing = [n for n in names if n not in data]
    unknown = [k for k in data if k not in names]
    if missing or unknown:
        raise DataError(
            f"theta needs exactly {', '.join(names)}"
            + (f"; missing {', '.join(missing)}" if missing else "")
            + (f"; unknown {', '.join(unknown)}" if unknown else ""),
            name,
        )
    out = {}
    for k in names:
        v = data[k]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise DataError(f"theta {k} = {v!r} is not a finite number", name)
        out[k] = float(v)
    return out


def assemble_trials(
    events: Mapping[str, list[tuple[int, RelationalEvent]]],
    spans: Mapping[str, tuple[float, float]] | None,
    *,
    events_file: str = "events.csv",
    trials_file: str = "trials.csv",
) -> list[TrialLog]:
    """TrialLogs from read_events and read_trials; without spans, first to last event.

    With spans the trials come in trials-file order (trials without events included); every
    events trial must be listed and every event must lie in its trial's ``[start, end]``.
    """
    if spans is None:
        return [
            TrialLog(t, evs[0][1].time, evs[-1][1].time, tuple(e for _, e in evs))
            for t, evs in events.items()
        ]
    for t, evs in events.items():
        if t not in spans:
            raise DataError(f"trial {t} is not in {trials_file}", events_file, evs[0][0])
        start, end = spans[t]
        for line, e in evs:
            if not start <= e.time <= end:
                raise DataError(
                    f"time {e.time:g} is outside trial {t}'s span [{start:g}, {end:g}] in {trials_file}",
                    events_file,
                    line,
                )
    return [
        TrialLog(t, start, end, tuple(e for _, e in events.get(t, [])))
        for t, (start, end) in spans.items()
    ]


def trust_table(
    overall: Mapping[str, float],
    per_trial: Mapping[str, Mapping[str, float]],
    trials: Sequence[str],
    robots: Sequence[str],
    *,
    trust_file: str = "trust.csv",
) -> dict[str, dict[str, float]]:
    """``{trial: {robot: G}}`` for every trial and robot, or DataError naming what is missing."""
    out: dict[str, dict[str, float]] = {}
    for t in trials:
        source = per_trial.get(t, {}) if per_trial else overall
        missing = [r for r in robots if r not in source]
        if missing:
            where = f" for trial {t}" if per_trial else ""
            raise DataError(f"no trust{where} for robot(s) {', '.join(missing)}", trust_file)
        out[t] = {r: float(source[r]) for r in robots}
    return out


def reported_trials(
    per_trial: Mapping[str, Mapping[str, float]], trials: Sequence[str], robots: Sequence[str]
) -> tuple[list[str], dict[str, list[str]]]:
    """The trials with reported trust for every robot, and each other trial's missing robots."""
    kept: list[str] = []
    left: dict[str, list[str]] = {}
    for t in trials:
        missing = [r for r in robots if r not in per_trial.get(t, {})]
        if missing:
            left[t] = missing
        else:
            kept.append(t)
    return kept, left


__all__ = [
    "TIME_COLUMNS",
    "assemble_trials",
    "on_one_clock",
    "parse_moment",
    "read_events",
    "read_theta",
    "read_trial_times",
    "read_trials",
    "read_trust",
    "reported_trials",
    "trust_table",
    "with_times",
]


# -- writers: the same formats, so that `sartrust fit`/`infer` read back exactly what was written --

EVENTS_COLUMNS = ("trial", "time", "sender", "receiver", "type", "weight")


def write_events(path: str | Path, logs: Iterable[TrialLog]) -> None:
    """``events.csv`` of `logs`; times and weights as ``repr`` so they read back exactly."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(EVENTS_COLUMNS)
        for log in logs:
            for e in log.events:
                writer.writerow(
                    [log.trial, repr(e.time), e.sender, e.receiver, e.type, repr(e.weight)]
                )


def write_trials(path: str | Path, logs: Iterable[TrialLog]) -> None:
    """``trials.csv``: one row ``trial,start,end`` per log, and ``created_at,ended_at`` (the
    logs' ``started_at``/``ended_at`` as seconds, ``repr``; an empty cell: not known) when any
    log has one, so that ``read_trial_times`` reads them back exactly."""
    logs = list(logs)
    timed = any(log.started_at is not None or log.ended_at is not None for log in logs)

    def moment(x: float | None) -> str:
        return "" if x is None else repr(float(x))

    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(["trial", "start", "end", *(TIME_COLUMNS if timed else ())])
        for log in logs:
            row = [log.trial, repr(log.start), repr(log.end)]
            if timed:
                row += [moment(log.started_at), moment(log.ended_at)]
            writer.writerow(row)


def write_trust(path: str | Path, trust: Mapping[str, Mapping[str, float]]) -> None:
    """``trust.csv`` in its per-trial form: ``trial,receiver,trust`` from {trial: {robot: G}}."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(["trial", "receiver", "trust"])
        for trial, by_robot in trust.items():
            for robot, value in sorted(by_robot.items()):
                writer.writerow([trial, robot, repr(float(value))])


def write_outcomes(path: str | Path, logs: Iterable[TrialLog]) -> None:
    """``outcomes.csv`` (``trial,time,robot,kind``) of `logs`: what ``--outcomes`` reads."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(["trial", "time", "robot", "kind"])
        for log in logs:
            for o in log.outcomes:
                writer.writerow([log.trial, repr(o.time), o.robot, o.kind])


def write_exposures(path: str | Path, logs: Iterable[TrialLog]) -> None:
    """``exposures.csv`` (``trial,time,robot,seconds``) of `logs`: what ``--exposures`` reads."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(["trial", "time", "robot", "seconds"])
        for log in logs:
            for x in log.exposures:
                writer.writerow([log.trial, repr(x.time), x.robot, repr(x.seconds)])


def write_logs(
    folder: str | Path, logs: Sequence[TrialLog], trust: Mapping[str, Mapping[str, float]]
) -> None:
    """``events.csv``, ``trials.csv`` and ``trust.csv`` of `logs` in `folder` (created)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_events(folder / "events.csv", logs)
    write_trials(folder / "trials.csv", logs)
    write_trust(folder / "trust.csv", trust)
