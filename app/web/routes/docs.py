"""The OpenAPI schema and its interactive page, for logged-in experimenters only."""

from __future__ import annotations

import base64
import hashlib
import re

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse

from app.web.auth import GUARD
from app.web.headers import CSP

router = APIRouter(dependencies=[GUARD], include_in_schema=False)


@router.get("/openapi.json", name="openapi")
async def openapi(request: Request) -> JSONResponse:
    return JSONResponse(request.app.openapi())


@router.get("/docs", name="swagger", response_class=HTMLResponse)
async def docs(request: Request) -> HTMLResponse:
    page = get_swagger_ui_html(openapi_url="/openapi.json", title="SARTrust API")
    # FastAPI's page loads Swagger UI from elsewhere and starts it with one inline script:
    # this page's policy allows the origins the page itself names and that one script, by
    # its hash, and nothing else inline
    body = bytes(page.body).decode()
    hashes = " ".join(
        "'sha256-" + base64.b64encode(hashlib.sha256(m.encode()).digest()).decode() + "'"
        for m in re.findall(r"<script>(.*?)</script>", body, flags=re.S)
    )
    origins = " ".join(sorted(set(re.findall(r'(?:src|href)="(https://[^/"]+)', body))))
    page.headers["content-security-policy"] = (
        CSP.replace("script-src 'self'", f"script-src 'self' {origins} {hashes}")
        .replace("style-src 'self'", f"style-src 'self' {origins}")
        .replace("img-src 'self'", f"img-src 'self' {origins}")
    )
    return page


__all__ = ["router"]
