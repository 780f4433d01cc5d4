"""The OpenAPI schema and its interactive page, for logged-in experimenters only."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse

from app.web.auth import GUARD

router = APIRouter(dependencies=[GUARD], include_in_schema=False)


@router.get("/openapi.json", name="openapi")
async def openapi(request: Request) -> JSONResponse:
    return JSONResponse(request.app.openapi())


@router.get("/docs", name="swagger", response_class=HTMLResponse)
async def docs(request: Request) -> HTMLResponse:
    return get_swagger_ui_html(openapi_url="/openapi.json", title="SARTrust API")


__all__ = ["router"]
