"""``GET /metrics``: the Prometheus metrics (app/web/prometheus.py) behind a bearer token; with
peer workers (``--workers N``) those of every worker, added up (``?scope=worker``: this one's)."""

from __future__ import annotations

import asyncio
import logging
from typing import TYPE_CHECKING

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import PlainTextResponse, Response

from app.web.prometheus import CONTENT_TYPE, merge

if TYPE_CHECKING:
    import httpx

log = logging.getLogger(__name__)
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
    # counting participants reads the database: in a thread, while the peers answer
    own = asyncio.to_thread(metrics.render)
    peers = settings.peer_urls()
    if not peers or request.query_params.get("scope") == "worker":
        return Response(await own, media_type=CONTENT_TYPE)
    auth = {"Authorization": request.headers["authorization"]}
    import httpx  # only with peer workers: a server's start does not import it

    async with httpx.AsyncClient(timeout=PEER_TIMEOUT) as client:
        texts = await asyncio.gather(own, *(_peer(client, url, auth) for url in peers))
    body = merge(texts[0].decode(), dict(zip(peers, texts[1:], strict=True)))
    return Response(body, media_type=CONTENT_TYPE)


#: seconds a peer worker has to answer; a peer that does not is counted down
PEER_TIMEOUT = 5.0


async def _peer(client: httpx.AsyncClient, url: str, auth: dict[str, str]) -> str | None:
    """A peer worker's own metrics, or None (said in the log) when it does not answer."""
    import httpx

    try:
        r = await client.get(f"{url}/metrics", params={"scope": "worker"}, headers=auth)
        r.raise_for_status()
    except httpx.HTTPError as exc:
        log.warning("metrics: the worker at %s did not answer (%s)", url, exc)
        return None
    return r.text


__all__ = ["router"]
