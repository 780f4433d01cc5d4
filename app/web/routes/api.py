"""JSON API: trial status, health, and (when enabled) the live server's timing metrics."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, HTTPException
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session

from app.data.repositories import trials as trials_repo
from app.web.auth import require_admin
from app.web.deps import ManagerDep, SettingsDep

router = APIRouter(prefix="/api", tags=["api"])


@router.get("/health")
async def health(manager: ManagerDep) -> dict:
    """Liveness: the server process answers."""
    return {"ok": True, "rooms": len(manager.rooms)}


@router.get("/health/ready")
async def ready(manager: ManagerDep) -> JSONResponse:
    """Readiness: the database can be written now (503 with the reason when it cannot)."""
    from app.data.db import NotWritable, check_writable

    if manager.fenced:  # several workers: this one lost its heartbeat and hosts nothing now
        return JSONResponse(
            {"ok": False, "database": "heartbeat lost"}, status_code=503,
            headers={"Retry-After": "5"},
        )  # fmt: skip
    try:
        await manager.read(lambda s: check_writable(manager.engine))
    except NotWritable as exc:
        return JSONResponse(
            {"ok": False, "database": "not writable", "detail": str(exc)[:300]},
            status_code=503,
            headers={"Retry-After": "30"},
        )
    return JSONResponse({"ok": True, "database": "writable"})


#: what the participant's own trial API shows: no more than their view does (no seed, from
#: which the gas building and the explosion time follow; no autonomy levels, condition or
#: controller; no count of game events, some of which the view hides). The experimenter's full
#: trial details are on the console's guarded routes.
PARTICIPANT_TRIAL_FIELDS = (
    "token", "status", "status_reason", "kind", "tick", "time", "n_inputs",
    "n_relational_events", "outcome", "replaced_by",
)  # fmt: skip


@router.get("/trials/{trial_token}")
async def trial_status(trial_token: str, manager: ManagerDep) -> dict:
    """A trial's committed state as its participant may see it: status, tick, time, counts of
    their inputs and of the messages, the outcome (see ``PARTICIPANT_TRIAL_FIELDS``)."""
    if not 8 <= len(trial_token) <= 64:
        raise HTTPException(404, "unknown trial")

    def summary(s: Session) -> dict[str, Any] | None:
        trial = trials_repo.trial_by_token(s, trial_token)
        return trials_repo.trial_summary(s, trial) if trial is not None else None

    found = await manager.read(summary)
    if found is None:
        raise HTTPException(404, "unknown trial")
    return {key: found[key] for key in PARTICIPANT_TRIAL_FIELDS}


@router.get("/metrics", dependencies=[Depends(require_admin)])
async def metrics(manager: ManagerDep, settings: SettingsDep) -> dict:
    if not settings.metrics_enabled:
        raise HTTPException(404, "metrics are disabled (SARTRUST_METRICS_ENABLED=1)")
    running = sum(1 for r in manager.rooms.values() if str(r.status) == "running")
    return {"rooms": len(manager.rooms), "running": running, **manager.metrics.summary()}


@router.post("/metrics/reset", dependencies=[Depends(require_admin)])
async def reset_metrics(manager: ManagerDep, settings: SettingsDep) -> dict:
    if not settings.metrics_enabled:
        raise HTTPException(404, "metrics are disabled (SARTRUST_METRICS_ENABLED=1)")
    manager.metrics.reset()
    return {"ok": True}
