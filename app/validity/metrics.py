"""The validity metrics of one method over a cell's participants (`score`), and the table."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.validity.estimates import HALF_STEP, Estimates
from app.validity.generators import (
    DROP_THRESHOLD,
    HIGH_TRUST,
)
from app.validity.synthetic import SyntheticParticipant


# -- the metrics -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Row:
    generator: str
    commands: float  # median commands per trial
    method: str
    rmse: float
    mean_rmse: float
    corr: float
    cover80: float  # NaN: no band
    delay: float  # median s; NaN: nothing detected
    detected: float
    false_alarm: float
    n_windows: int
    n_drops: int
    n_quiet: int  # trials without a drop with a window end where R1's latent trust >= 0.6
    gap: float = math.nan  # RMSE minus the limit's (the generator's exact posterior), if known

    def as_dict(self) -> dict[str, object]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def score(
    generator: str,
    n_commands: float,
    method: str,
    people: Sequence[SyntheticParticipant],
    estimates: Sequence[Estimates],
) -> Row:
    """The metrics of one method over the participants of a cell."""
    err, lv, tv, inside, has_band = [], [], [], [], False
    mean_err = []
    delays, n_drops, n_detected, n_quiet, n_alarms = [], 0, 0, 0, 0
    for p, est in zip(people, estimates, strict=True):
        by_trial = {t.log.trial: t for t in p.trials}
        rows: dict[tuple[str, str], list[int]] = {}
        for i, (tid, robot) in enumerate(zip(est.trial, est.robot, strict=True)):
            rows.setdefault((tid, robot), []).append(i)
        for (tid, robot), idx in rows.items():
            trial = by_trial[tid]
            truth = [trial.truth.at(est.time[i])[robot] for i in idx]
            level = [est.level[i] for i in idx]
            for i, g, x in zip(idx, truth, level, strict=True):
                err.append(x - g)
                lv.append(x)
                tv.append(g)
                if not math.isnan(est.lo[i]):
                    has_band = True
                    inside.append(
                        est.lo[i] - HALF_STEP <= g + 1e-12 and g <= est.hi[i] + HALF_STEP + 1e-12
                    )
            mean_err.append(float(np.mean(level) - np.mean(truth)))
            if robot != "R1":
                continue
            times = [est.time[i] for i in idx]
            threshold = trial.drop_threshold()
            if trial.drop_at is not None and threshold is not None:
                if any(t >= trial.drop_at for t in times):
                    n_drops += 1
                    hit = next(
                        (
                            t
                            for t, x in zip(times, level, strict=True)
                            if t >= trial.drop_at and x < threshold
                        ),
                        None,
                    )
                    if hit is not None:
                        n_detected += 1
                        delays.append(hit - trial.drop_at)
            else:
                high = [x for g, x in zip(truth, level, strict=True) if g >= HIGH_TRUST]
                if high:
                    n_quiet += 1
                    n_alarms += any(x < DROP_THRESHOLD for x in high)
    lv_a, tv_a = np.array(lv), np.array(tv)
    corr = float(np.corrcoef(lv_a, tv_a)[0, 1]) if lv_a.std() > 0 and tv_a.std() > 0 else math.nan
    return Row(
        generator=generator,
        commands=n_commands,
        method=method,
        rmse=float(np.sqrt(np.mean(np.square(err)))),
        mean_rmse=float(np.sqrt(np.mean(np.square(mean_err)))),
        corr=corr,
        cover80=float(np.mean(inside)) if has_band else math.nan,
        delay=float(np.median(delays)) if delays else math.nan,
        detected=n_detected / n_drops if n_drops else math.nan,
        false_alarm=n_alarms / n_quiet if n_quiet else math.nan,
        n_windows=len(err),
        n_drops=n_drops,
        n_quiet=n_quiet,
    )


# -- the table ---------------------------------------------------------------------------------
COLUMNS = (
    ("generator", "generator"),
    ("commands", "commands/trial"),
    ("method", "method"),
    ("rmse", "RMSE"),
    ("gap", "gap to limit"),
    ("mean_rmse", "mean RMSE"),
    ("corr", "corr"),
    ("cover80", "80% cover"),
    ("delay", "delay s"),
    ("detected", "detected"),
    ("false_alarm", "false alarms"),
)


def _fmt(key: str, value: object) -> str:
    if isinstance(value, float):
        if math.isnan(value):
            return "—"
        if key in ("cover80", "detected", "false_alarm"):
            return f"{100 * value:.0f}%"
        if key == "delay":
            return f"{value:.0f}"
        if key == "commands":
            return f"{value:g}"
        if key == "gap":
            return f"{value:+.3f}"
        return f"{value:.3f}"
    return str(value)


def markdown_table(rows: Sequence[Row]) -> str:
    lines = [
        "| " + " | ".join(title for _, title in COLUMNS) + " |",
        "|" + "|".join("---" for _ in COLUMNS) + "|",
    ]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(k, getattr(row, k)) for k, _ in COLUMNS) + " |")
    return "\n".join(lines)


__all__ = ["COLUMNS", "Row", "markdown_table", "score"]
