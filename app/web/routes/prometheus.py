"""``GET /metrics``: the Prometheus metrics (app/web/prometheus.py) behind a bearer token."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import PlainTextResponse, Response

from app.web.prometheus import CONTENT_TYPE

router = APIRouter(include_in_schema=False)


@router.get("/metrics")
async def metrics(request: Request) -> Response:
    settings = request.app.state.settings.prometheus
    metrics = getattr(request.app.state, "metrics", None)
    if settings.token is None or metrics is None:
        # off, or served on an address of their own (SARTRUST_PROMETHEUS__LISTEN)
        raise HTTPException(404, "Prometheus metrics are off here (SARTRUST_PROMETHEUS__TOKEN)")
    if not settings.token_ok(request.headers.get("authorization")):
        return PlainTextResponse(
            "metrics need 'Authorization: Bearer TOKEN' (SARTRUST_PROMETHEUS__TOKEN)\n",
            status_code=401,
            headers={"WWW-Authenticate": 'Bearer realm="metrics"'},
        )
    body = await asyncio.to_thread(metrics.render)  # counting participants reads the database
    return Response(body, media_type=CONTENT_TYPE)


__all__ = ["router"]
