"""A trial as the experimenter sees it: everything logged, shaped for the console's plots.

Pure row builders over the database (no web code): the trust windows per robot (posterior mean,
a central 90% credible band from the grid posterior, the trust level the strategy used, the
autonomy decided, the PEM period), autonomy changes, the message log with repair strategies,
the outcome, and which participant and study slot the trial belongs to.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app.data.models import OutcomeRow, Trial
from app.data.repositories import study as study_repo
from app.data.repositories import trials as trials_repo

#: the filter's grid g = 0, 0.1, ..., 1 (SPEC §3)
BAND = (0.05, 0.95)


def credible_band(posterior: list[float], grid: np.ndarray | None = None) -> tuple[float, float]:
    """The central 90% interval of a grid posterior: its 5% and 95% quantiles (the smallest grid
    points whose cumulative mass reaches 0.05 and 0.95)."""
    p = np.asarray(posterior, dtype=float)
    p = p / p.sum()
    g = grid if grid is not None else np.linspace(0.0, 1.0, len(p))
    cdf = np.cumsum(p)
    lo = g[min(int(np.searchsorted(cdf, BAND[0] - 1e-12)), len(g) - 1)]
    hi = g[min(int(np.searchsorted(cdf, BAND[1] - 1e-12)), len(g) - 1)]
    return round(float(lo), 4), round(float(hi), 4)


def window_rows(s: Session, trial_id: int, *, after_id: int = 0) -> list[dict[str, Any]]:
    rows = []
    for w in trials_repo.trust_windows(s, trial_id, after_id=after_id):
        data = w.data or {}
        posterior = [float(x) for x in w.posterior]
        grid = np.linspace(0.0, 1.0, len(posterior))
        mean = data.get("trust_mean")
        if mean is None:
            mean = float(np.dot(grid, posterior) / sum(posterior))
        lo, hi = credible_band(posterior, grid)
        rows.append(
            {
                "id": w.id,
                "robot": w.robot,
                "window": w.window,
                "tick": w.tick,
                "t_start": w.t_start,
                "t_end": w.t_end,
                "mean": round(float(mean), 4),
                "lo": lo,
                "hi": hi,
                "level": w.level,
                "autonomy": data.get("autonomy"),
                "period": data.get("period"),
                "inflection": data.get("inflection"),
                "repair": data.get("repair"),
                "n_events": data.get("n_events"),
            }
        )
    return rows


def message_rows(s: Session, trial_id: int, *, after_id: int = 0) -> list[dict[str, Any]]:
    return [
        {
            "id": e.id,
            "time": round(e.time, 2),
            "sender": e.sender,
            "receiver": e.receiver,
            "type": e.type,
            "text": e.text,
            "strategy": e.strategy,
        }
        for e in trials_repo.relational_events(s, trial_id, after_id=after_id)
    ]


def autonomy_rows(s: Session, trial_id: int) -> list[dict[str, Any]]:
    return [
        {"time": a.time, "robot": a.robot, "level": a.level, "repair": a.repair, "source": a.source}
        for a in trials_repo.autonomy_changes(s, trial_id)
    ]


def outcome_summary(outcome: OutcomeRow | None) -> dict[str, Any] | None:
    """A trial's outcome as the console shows it (None: the trial has none yet)."""
    if outcome is None:
        return None
    return {
        "success": outcome.success,
        "reason": outcome.reason,
        "time": outcome.time,
        "commands": outcome.n_commands,
    }


def trial_details(s: Session, trial: Trial) -> dict[str, Any]:
    """Everything the console shows of one trial (its full, hidden-state-included record)."""
    st = study_repo.study_trial_for(s, trial.id)
    if st is None and trial.replaces_id is not None:
        st = study_repo.study_trial_for(s, trial.replaces_id)
    participant = study_repo.participant(s, st.participant_id) if st is not None else None
    outcome = trials_repo.outcome_of(s, trial.id)
    config = trial.controller_config or {}
    return {
        "token": trial.token,
        "kind": trial.kind,
        "label": trial.label,
        "status": trial.status,
        "status_reason": trial.status_reason,
        "seed": trial.seed,
        "time": trial.time,
        "time_limit": (trial.settings or {}).get("time_limit"),
        "initial_autonomy": trial.autonomy,
        "initial_repair": trial.repair,
        "strategy": config.get("strategy"),
        "participant": participant.code if participant is not None else None,
        "study": participant.study if participant is not None else None,
        "phase": st.phase if st is not None else trial.kind,
        "condition": st.condition if st is not None else None,
        "index": st.index if st is not None else None,
        "outcome": outcome_summary(outcome),
        "windows": window_rows(s, trial.id),
        "autonomy": autonomy_rows(s, trial.id),
        "messages": message_rows(s, trial.id),
    }


__all__ = ["credible_band", "message_rows", "outcome_summary", "trial_details", "window_rows"]
