"""What a simulated study did, read back from its database: success by condition and autonomy."""

from __future__ import annotations

import itertools
from collections import defaultdict
from typing import Any

from sqlalchemy import Engine

from app.data.repositories import monitoring
from app.data.repositories import study as study_repo
from app.data.repositories import trials as trials_repo
from app.study.protocol import OUTCOME_NAMES

#: autonomy bins of the success table: [0.1, 0.3), [0.3, 0.5), [0.5, 0.7), [0.7, 0.9]
AUTONOMY_BINS = (0.1, 0.3, 0.5, 0.7, 0.9)


def mean_autonomy(changes: list[tuple[float, str, float]], end: float) -> float:
    """Time-weighted mean autonomy over both robots from (time, robot, level) changes."""
    by_robot: dict[str, list[tuple[float, float]]] = defaultdict(list)
    for t, robot, level in sorted(changes):
        by_robot[robot].append((t, level))
    means = []
    for series in by_robot.values():
        total = weighted = 0.0
        for (t, level), nxt in zip(series, [*series[1:], (end, 0.0)], strict=True):
            span = max(0.0, min(nxt[0], end) - t)
            total += span
            weighted += span * level
        means.append(weighted / total if total > 0 else series[-1][1])
    return sum(means) / len(means) if means else float("nan")


def autonomy_bin(level: float) -> str:
    edges = AUTONOMY_BINS
    for lo, hi in itertools.pairwise(edges):
        if level < hi or hi == edges[-1]:
            return f"{lo:.1f}-{hi:.1f}"
    return f"{edges[-2]:.1f}-{edges[-1]:.1f}"  # pragma: no cover


def study_summary(engine: Engine, study: str) -> dict[str, Any]:
    """Main-phase success, duration and commands by condition and by mean autonomy."""
    from sqlalchemy.orm import Session

    rows: list[dict[str, Any]] = []
    with Session(engine) as s:
        participants = monitoring.participants(s, study)
        trials = study_repo.trials_in_phase(s, [p.id for p in participants], phase="main")
        for st in trials:
            outcome = trials_repo.outcome_of(s, st.trial_id)
            if outcome is None:
                continue
            changes = [
                (c.time, c.robot, c.level)
                for c in trials_repo.autonomy_changes(s, st.trial_id)
                if c.level is not None
            ]
            rows.append(
                {
                    "condition": st.condition,
                    "strategy": st.strategy,
                    "success": bool(outcome.success),
                    "reason": outcome.reason,
                    "time": float(outcome.time),
                    "commands": int(outcome.n_commands),
                    "autonomy": mean_autonomy(changes, float(outcome.time)),
                }
            )
        grounding: dict[str, int] = defaultdict(int)
        for p in participants:
            grounding[str((p.grounding or {}).get("source"))] += 1

    def table(key: str) -> dict[str, dict[str, Any]]:
        groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for r in rows:
            groups[r[key] if key != "autonomy" else autonomy_bin(r["autonomy"])].append(r)
        out = {}
        for name in sorted(groups):
            g = groups[name]
            ok = [r for r in g if r["success"]]
            out[name] = {
                "trials": len(g),
                "success_rate": round(len(ok) / len(g), 4),
                "explosions": sum(1 for r in g if r["reason"] == "explosion"),
                "duration_success": round(sum(r["time"] for r in ok) / len(ok), 2) if ok else None,
                "commands": round(sum(r["commands"] for r in g) / len(g), 2),
            }
        return out

    by_condition_autonomy: dict[str, dict[str, dict[str, Any]]] = {}
    for cond in sorted({str(r["condition"]) for r in rows}):
        sub = [r for r in rows if str(r["condition"]) == cond]
        groups: dict[str, list[bool]] = defaultdict(list)
        for r in sub:
            groups[autonomy_bin(r["autonomy"])].append(r["success"])
        by_condition_autonomy[cond] = {
            b: {"trials": len(v), "success_rate": round(sum(v) / len(v), 4)}
            for b, v in sorted(groups.items())
        }
    return {
        "participants": len(participants),
        "completed": sum(1 for p in participants if p.status == "completed"),
        "outcomes": {
            name: sum(1 for p in participants if p.outcome == name) for name in OUTCOME_NAMES
        },
        "grounding": dict(grounding),
        "by_condition": table("condition"),
        "by_autonomy": table("autonomy"),
        "by_condition_and_autonomy": by_condition_autonomy,
    }


__all__ = ["AUTONOMY_BINS", "autonomy_bin", "mean_autonomy", "study_summary"]
