"""The experimenter console's pages (all behind login)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse
from sqlalchemy import func, select
from starlette.concurrency import run_in_threadpool

from app.data.study_models import StudyParticipant
from app.web.auth import GUARD
from app.web.templating import templates

router = APIRouter(prefix="/console", tags=["console"], dependencies=[GUARD])


def render(request: Request, name: str, context: dict[str, Any], status: int = 200) -> HTMLResponse:
    context = {"csrf_token": request.state.csrf_token, **context}
    return templates.TemplateResponse(request, name, context, status_code=status)


def _studies(request: Request) -> list[dict[str, Any]]:
    with request.app.state.live.sessions() as s:
        counts: dict[str, dict[str, int]] = {}
        for study, status, n in s.execute(
            select(StudyParticipant.study, StudyParticipant.status, func.count()).group_by(
                StudyParticipant.study, StudyParticipant.status
            )
        ):
            counts.setdefault(study, {})[status] = n
    name = request.app.state.protocol.name
    counts.setdefault(name, {})
    return [{"name": k, "counts": v, "current": k == name} for k, v in sorted(counts.items())]


@router.get("", response_class=HTMLResponse, name="console_home")
async def home(request: Request) -> HTMLResponse:
    studies = await run_in_threadpool(_studies, request)
    return render(request, "console/home.html", {"studies": studies})


__all__ = ["router"]
